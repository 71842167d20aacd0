"""laserline.evaluation.sweep: height bands, mounted lasers replayed from the records' spec, scoring."""

import numpy as np
import pytest

from laserline.evaluation.metrics import NYU_PROTOCOL
from laserline.evaluation.sweep import SweepScores, height_above_floor, make_sweep, mounted_references, read_sweep
from laserline.geometry.camera import NYU_COLOR_CAMERA, Size
from laserline.records import RecordSet


def test_height_above_floor_of_a_level_camera():
    depth = np.full((480, 640), 2.0, np.float32)
    h = height_above_floor(depth, NYU_COLOR_CAMERA.K, np.array([0.0, 1.0, 0.0]), 1.5)
    v = np.arange(480)
    expect = 1.5 - 2.0 * (v - NYU_COLOR_CAMERA.cy) / NYU_COLOR_CAMERA.fy  # y down in the image is down in the room
    assert np.allclose(h[:, 100], expect, atol=1e-5)
    depth[0, 0] = 0
    assert np.isnan(height_above_floor(depth, NYU_COLOR_CAMERA.K, np.array([0.0, 1.0, 0.0]), 1.5)[0, 0])


def test_mounted_laser_at_the_records_heights_is_the_records_reference_bit_for_bit(noisy_records, tmp_path):
    """hokuyo-utm30lx (noise and dropout on): the sweep's 0.8 m laser is the base set's, its 0.4 m
    laser the 0.4 m overlay's - the same noise draw, the same filter, the same bits."""
    make_sweep(noisy_records, tmp_path / "s", [0.4, 0.8, 3.5], mount_laser=True, progress=False)
    rs, spec = read_sweep(tmp_path / "s")
    assert spec["mounted"] and spec["heights_m"] == [0.4, 0.8, 3.5]
    over = RecordSet(noisy_records, overlay=noisy_records / "laser-0.40m")
    for i in range(len(rs)):
        s = rs.sample(i, ["mounted_reference_64x48", "mounted_laser_valid", "reference_64x48"])
        assert list(s["mounted_laser_valid"]) == [1, 1, 0]  # 3.5 m: above the synthetic rooms' ceilings
        assert np.array_equal(s["mounted_reference_64x48"][1], s["reference_64x48"])
        assert np.array_equal(s["mounted_reference_64x48"][0], over.sample(i, ["reference_64x48"])["reference_64x48"])
        assert not s["mounted_reference_64x48"][2].any()
    # at full resolution too, called as a library function on a stored sample
    base = RecordSet(noisy_records)
    s = base.sample(0, ["depth", "intrinsics", "gravity_cam", "camera_height_m", "frame_id", "reference"])
    maps, valid = mounted_references(s, base.reference_spec, [0.8], [None, Size(64, 48)])
    assert valid.tolist() == [1] and np.array_equal(maps[None][0], s["reference"])
    # another frame id is another noise draw: the replay really depends on it
    other, _ = mounted_references({**s, "frame_id": "99999"}, base.reference_spec, [0.8], [None])
    assert not np.array_equal(other[None][0], s["reference"])


def test_a_kitti_set_cannot_mount_a_laser(tmp_path, noisy_records):
    import json
    import shutil

    from laserline.errors import LaserlineError

    copy = tmp_path / "r"
    shutil.copytree(noisy_records, copy)
    m = json.loads((copy / "manifest.json").read_text())
    m["reference"]["sensor"] = None  # a real laser's records: nothing to re-simulate
    (copy / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(LaserlineError, match="--mount-laser needs records whose laser was simulated"):
        make_sweep(copy, tmp_path / "s", [0.8], mount_laser=True, progress=False)


def test_sweep_overlay_finds_its_base_by_a_relative_path(noisy_records, tmp_path):
    import shutil

    shutil.copytree(noisy_records, tmp_path / "moved" / "r")
    make_sweep(tmp_path / "moved" / "r", tmp_path / "moved" / "s", [0.8], progress=False)
    shutil.move(str(tmp_path / "moved"), str(tmp_path / "again"))  # records and sweep moved together
    rs, _ = read_sweep(tmp_path / "again" / "s")
    assert rs.directory == (tmp_path / "again" / "r").resolve() and len(rs) == len(RecordSet(noisy_records))


class TestSweepScores:
    def test_band_and_mounted_rows(self):
        gt = np.full((480, 640), 2.0)
        hmap = np.tile(np.linspace(0.0, 2.0, 480)[:, None], (1, 640))
        scores = SweepScores([0.5, 1.5], 0.05, NYU_PROTOCOL)
        pred = gt.copy()
        pred[hmap > 1.0] = 2.5  # wrong above 1 m
        scores.add_band(pred, gt, hmap)
        scores.add_mounted(0, gt, gt)
        rows = {(r["set"], r["height_m"]): r for r in scores.rows("m")}
        assert rows["band", 0.5]["rms"] == pytest.approx(0.0) and rows["band", 1.5]["rms"] == pytest.approx(0.5)
        assert rows["band", 0.5]["pixels"] > 0 and rows["mounted", 0.5]["rms"] == pytest.approx(0.0)
        assert np.isnan(rows["mounted", 1.5]["rms"]) and rows["mounted", 1.5]["pixels"] == 0

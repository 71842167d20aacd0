"""laserline.tasks.sweep: the sweep set through the one job (mounted lasers replayed from the
records' spec, bit for bit), resumable, shard by shard."""

import numpy as np
import pytest

from laserline.geometry.camera import Size
from laserline.records import RecordSet
from laserline.tasks.sweep import make_sweep, mounted_references, read_sweep
from tests.records.test_manifest import assert_round_trip


def test_mounted_laser_at_the_records_heights_is_the_records_reference_bit_for_bit(noisy_records, tmp_path):
    """hokuyo-utm30lx (noise and dropout on): the sweep's 0.8 m laser is the base set's, its 0.4 m
    laser the 0.4 m overlay's - the same noise draw, the same filter, the same bits."""
    make_sweep(noisy_records, tmp_path / "s", [0.4, 0.8, 3.5], mount_laser=True, progress=False)
    rs, spec = read_sweep(tmp_path / "s")
    assert spec.mounted and spec.heights_m == (0.4, 0.8, 3.5)
    over = RecordSet(noisy_records, overlay=noisy_records / "laser-0.40m")
    for i in range(len(rs)):
        s = rs.row(i, ["mounted_reference_64x48", "mounted_laser_valid", "reference_64x48"])
        assert list(s["mounted_laser_valid"]) == [1, 1, 0]  # 3.5 m: above the synthetic rooms' ceilings
        assert np.array_equal(s["mounted_reference_64x48"][1], s["reference_64x48"])
        assert np.array_equal(s["mounted_reference_64x48"][0], over.row(i, ["reference_64x48"])["reference_64x48"])
        assert not s["mounted_reference_64x48"][2].any()
    # at full resolution too, called as a library function on a stored sample
    base = RecordSet(noisy_records)
    s = base.row(0, ["depth", "intrinsics", "gravity_cam", "camera_height_m", "frame_id", "reference"])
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


def test_the_sweep_set_round_trips_resumes_and_refuses_another_sweep(noisy_records, tmp_path):
    out = make_sweep(noisy_records, tmp_path / "s", [0.4, 0.8], progress=False)
    m = assert_round_trip(out)
    base = RecordSet(noisy_records)
    assert m.layer == "sweep" and m.base.fingerprint == base.manifest.fingerprint and m.sweep.heights_m == (0.4, 0.8)
    assert [e.samples for e in m.shards] == [e.samples for e in base.shards] and m.inputs["files"] == 1
    first = {p.name: p.read_bytes() for p in out.glob("shard-*.h5")}
    (out / "shard-00000.h5").unlink()  # as if killed before this shard: the rerun writes it again, the same bytes
    make_sweep(noisy_records, out, [0.4, 0.8], progress=False)
    assert {p.name: p.read_bytes() for p in out.glob("shard-*.h5")} == first
    from laserline.errors import OutputDirectoryError

    with pytest.raises(OutputDirectoryError, match="another job's records"):
        make_sweep(noisy_records, out, [0.5], progress=False)

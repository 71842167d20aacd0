"""evaluate on the real KITTI fixture frame: KITTI's metrics, the input laser's own pixels,
and --gt benchmark frames without annotated ground truth listed, not dropped."""

import json
import shutil

import numpy as np
import pytest
from click.testing import CliRunner

pytest.importorskip("torch", reason="torch is the [train] extra: pip install -e '.[train]'")

from laserline.cli import main  # noqa: E402

from laserline.records import RecordSet  # noqa: E402

from ..conftest import shared_path  # noqa: E402


@pytest.fixture(scope="module")
def bench_records(tmp_path_factory):
    """prep-kitti --gt benchmark of the fixture drive's frame 5 (annotated) and a frame 7 (a copy
    of frame 5's files, with no annotated map), 64x48 copies; and a 2-iteration tiny checkpoint."""
    tmp = tmp_path_factory.mktemp("kitti_eval")
    base = tmp / "raw"
    shutil.copytree(shared_path("fixtures", "kitti", "raw"), base)
    drive = base / "2011_09_26" / "2011_09_26_drive_0001_sync"
    for sub, ext in (("velodyne_points", "bin"), ("image_02", "png")):
        shutil.copy(drive / sub / "data" / f"0000000005.{ext}", drive / sub / "data" / f"0000000007.{ext}")
    bench = tmp / "bench" / "2011_09_26_drive_0001_sync" / "proj_depth" / "groundtruth" / "image_02"
    bench.mkdir(parents=True)
    shutil.copy(
        shared_path(
            "fixtures",
            "kitti",
            "depth_benchmark",
            "2011_09_26_drive_0001_sync",
            "image_02",
            "groundtruth_0000000005.png",
        ),
        bench / "0000000005.png",
    )
    split = tmp / "test_files.txt"
    split.write_text("2011_09_26/2011_09_26_drive_0001_sync 5 l\n2011_09_26/2011_09_26_drive_0001_sync 7 l\n")
    r = CliRunner().invoke(
        main,
        [
            "prep-kitti",
            "--base",
            str(base),
            "--split-file",
            str(split),
            "--gt",
            "benchmark",
            "--benchmark-dir",
            str(tmp / "bench"),
            "--size",
            "64x48",
            "--out",
            str(tmp / "rec"),
        ],
    )
    assert r.exit_code == 0, r.output
    from laserline.model.train import CONFIGS, train

    ck = train([str(tmp / "rec")], tmp / "m", CONFIGS["tiny"], iters=2, progress=False)
    return base, tmp / "rec", ck


def test_laser_pixels_are_the_rings_own_points(bench_records):
    from laserline.geometry.velodyne import band_mask, project_to_depth, recover_rings, ring_nearest_polar
    from laserline.sources.kitti.reader import KittiDrive

    base, rec, _ = bench_records
    d = KittiDrive(base, "2011_09_26", "1")
    pts = d.velo(5)[:, :3].astype(np.float64)
    rings = recover_rings(pts)
    band = band_mask(pts)
    ring = ring_nearest_polar(pts, rings, 88.0, band)
    own = project_to_depth(pts[band & (rings == ring)], d.calib.P_image02_velo, *d.calib.image_size) > 0
    s = RecordSet(rec).row(0)
    assert np.array_equal(s["laser_pixels"].astype(bool), own) and own.sum() > 200
    # the scan's own points lie in the raw projected sweep, and the annotated map holds part of them
    assert (s["raw_depth"][own] > 0).all() and 0 < (s["depth"][own] > 0).sum() < own.sum()


def test_metrics_with_and_without_input_pixels(bench_records, tmp_path):
    from laserline.evaluation.metrics import KITTI_PROTOCOL, scored_mask

    _, rec, ck = bench_records
    r = CliRunner().invoke(
        main, ["evaluate", "--checkpoint", str(ck), "--records", str(rec), "--json", str(tmp_path / "e.json")]
    )
    assert r.exit_code == 0, r.output
    s = RecordSet(rec).row(0)
    scored = scored_mask(s["depth"], KITTI_PROTOCOL)
    own = int((scored & s["laser_pixels"].astype(bool)).sum())
    assert own > 0
    out = r.output
    assert "frames: 2 requested, 1 in the records, 1 scored; ground truth: benchmark" in out
    assert "1 frame(s) without usable annotated ground truth, not scored:" in out
    assert "2011_09_26/0001/0000000007: no_benchmark_gt" in out
    assert f"== all ground-truth pixels: {int(scored.sum())} px ==" in out
    assert f"== without the input laser's own pixels: {int(scored.sum()) - own} px ==" in out
    assert out.count("mean of 1 image(s)") == 2 and "pooled" in out and "silog" in out
    res = json.loads((tmp_path / "e.json").read_text())
    assert res["input_pixels"]["pixels"] == own
    for k in ("all", "without_input"):
        kitti = res["sets"][k]["kitti"]
        assert kitti["per_image_mean"] == pytest.approx(kitti["pooled"])  # one image: the same
    assert res["rms"] == pytest.approx(res["sets"]["all"]["kitti"]["per_image_mean"]["rmse"] / 1000.0)
    only = CliRunner().invoke(
        main, ["evaluate", "--checkpoint", str(ck), "--records", str(rec), "--exclude-input-pixels"]
    )
    assert only.exit_code == 0, only.output
    assert "== all ground-truth pixels" not in only.output and "== without the input laser's own pixels" in only.output

"""tasks.export (``laserline export``): point clouds and meshes in the level frame, read back with
open3d and trimesh; refusals that write nothing."""

import json

import numpy as np
import pytest
from click.testing import CliRunner
from laserline.cli import main

from laserline.geometry.camera import PinholeCamera
from laserline.geometry.gravity import R_level_cam_from_gravity, back_project_level
from laserline.records import RecordSet


@pytest.fixture(scope="module")
def checkpoint(tiny_records, tmp_path_factory):
    pytest.importorskip("torch", reason="torch is the [train] extra")
    from laserline.model.train import CONFIGS, train

    return train([str(tiny_records)], tmp_path_factory.mktemp("m"), CONFIGS["tiny"], iters=2, progress=False)


def test_export_reads_back_in_the_level_frame(tiny_records, checkpoint, tmp_path):
    import open3d as o3d
    import trimesh

    out = tmp_path / "exp"
    r = CliRunner().invoke(
        main,
        [
            "export",
            "--records",
            str(tiny_records),
            "--samples",
            "0-1",
            "--checkpoint",
            str(checkpoint),
            "--stride",
            "4",
            "--out",
            str(out),
            "--picture",
            str(tmp_path / "p.png"),
        ],
    )
    assert r.exit_code == 0, r.output
    rs = RecordSet(tiny_records)
    folders = sorted(p for p in out.iterdir() if p.is_dir())
    assert len(folders) == 2 and (tmp_path / "p.png").stat().st_size > 1000
    for i, folder in enumerate(folders):
        s = rs.row(i)
        H, W = s["depth"].shape
        cam = PinholeCamera.from_matrix(s["intrinsics"].astype(np.float64), W, H)
        R = R_level_cam_from_gravity(s["gravity_cam"].astype(np.float64))
        depth = s["depth"][::4, ::4]
        expected = back_project_level(s["depth"], cam, R)[::4, ::4][depth > 0]
        gt = o3d.io.read_point_cloud(str(folder / "ground_truth.ply"))
        assert len(gt.points) == int((depth > 0).sum()) and np.allclose(np.asarray(gt.points), expected, atol=1e-6)
        assert np.allclose(np.asarray(gt.colors), s["rgb"][::4, ::4][depth > 0] / 255.0, atol=1 / 255)
        h = float(s["camera_height_m"])
        z = np.asarray(gt.points)[:, 2]
        assert abs(np.percentile(z, 0.5) + h) < 0.05  # the floor lies at z = -camera_height_m
        pred = o3d.io.read_point_cloud(str(folder / "prediction.ply"))
        assert 0 < len(pred.points) <= depth.size
        scan = np.asarray(o3d.io.read_point_cloud(str(folder / "scan.ply")).points)
        assert len(scan) == int(np.isfinite(s["scan_ranges"]).sum())
        assert np.allclose(scan[:, 2], s["laser_origin_level"][2])
        assert s["laser_origin_level"][2] == pytest.approx(
            float(s["laser_height_m"]) - h, abs=1e-5
        )  # 0.8 m above the floor
        mesh = trimesh.load(folder / "reference_surface.ply", process=False)
        k = len(mesh.vertices) // 2
        assert len(mesh.vertices) == 2 * k and len(mesh.faces) == 2 * (k - 1) and k > 10
        assert np.allclose(mesh.vertices[0::2, 2], -h, atol=1e-6)
        glb = trimesh.load(folder / "reference_surface.glb")
        assert sum(len(g.faces) for g in glb.geometry.values()) == len(mesh.faces)
        info = json.loads((folder / "sample.json").read_text())
        assert info["counts"]["ground_truth_points"] == len(gt.points) and info["frame"].startswith("level frame")


def test_bad_sample_is_one_line_and_leaves_nothing(tiny_records, tmp_path):
    r = CliRunner().invoke(
        main, ["export", "--records", str(tiny_records), "--samples", "2,99", "--out", str(tmp_path / "e")]
    )
    assert r.exit_code == 2 and "--samples: 99 outside 0..3" in r.output and len(r.output.strip().splitlines()) == 1
    assert not (tmp_path / "e").exists()


def test_export_into_the_record_set_is_refused(tiny_records):
    before = sorted(p.name for p in tiny_records.iterdir())
    r = CliRunner().invoke(
        main, ["export", "--records", str(tiny_records), "--samples", "0", "--out", str(tiny_records)]
    )
    assert r.exit_code == 2 and "is (or is inside) a record set" in r.output
    assert sorted(p.name for p in tiny_records.iterdir()) == before

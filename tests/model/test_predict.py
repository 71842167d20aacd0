"""laserline.model.predict: depth PNGs, and an image plus a scan file replaying a record exactly."""

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="torch is the [train] extra: pip install -e '.[train]'")

from laserline.model.train import CONFIGS, load_checkpoint, train  # noqa: E402


def test_predict_writes_millimetre_pngs(tiny_records, tmp_path):
    import cv2
    from click.testing import CliRunner

    from laserline.cli import main

    ck = train([str(tiny_records)], tmp_path / "m", CONFIGS["tiny"], iters=2, progress=False)
    r = CliRunner().invoke(main, ["predict", "--checkpoint", str(ck), "--records", str(tiny_records), "--out", str(tmp_path / "p"), "--limit", "1"])
    assert r.exit_code == 0, r.output
    png = sorted((tmp_path / "p").glob("*[0-9].png"))[0]
    d = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
    assert d.dtype == np.uint16 and d.shape == (480, 640) and 100 < np.median(d) < 10000


def _record_scan(s):
    from laserline.records.schema import scan_from_columns

    return scan_from_columns(s)


def test_a_records_scan_file_gives_the_records_reference_bit_for_bit(noisy_records, tmp_path):
    """With a noisy sensor preset: the reference predict makes from a record's scan, gravity and
    intrinsics (through a scan file) is the record's own, at the checkpoint's input size."""
    from laserline.datasets.scan_file import read_scan_file, write_scan_file
    from laserline.geometry.camera import PinholeCamera, Size
    from laserline.model.predict import input_reference, input_size
    from laserline.model.train import checkpoint_reference_spec
    from laserline.records import RecordSet

    ck = train([str(noisy_records)], tmp_path / "m", CONFIGS["tiny"], iters=1, progress=False)
    _, meta = load_checkpoint(ck)
    spec = checkpoint_reference_spec(meta)
    assert spec.sensor.name == "hokuyo-utm30lx" and spec.seed == 7
    rs = RecordSet(noisy_records)
    for i in range(len(rs)):
        s = rs.sample(i)
        assert np.isnan(s["scan_ranges"]).any()  # the preset's dropout is on
        write_scan_file(tmp_path / "scan.json", _record_scan(s), s["gravity_cam"])
        scan, g = read_scan_file(tmp_path / "scan.json")
        camera = PinholeCamera.from_matrix(s["intrinsics"], 640, 480)
        size = input_size(meta, Size(640, 480))
        assert size == Size(64, 48)
        ref = input_reference(spec, scan, g, camera, size)
        assert ref.dtype == np.float32 and np.array_equal(ref, s["reference_64x48"])
        assert np.array_equal(input_reference(spec, scan, g, camera, Size(640, 480)), s["reference"])


def test_predict_from_an_image_and_a_scan_file_equals_predict_from_records(noisy_records, tmp_path):
    import cv2
    from click.testing import CliRunner

    from laserline.cli import main
    from laserline.datasets.scan_file import write_scan_file
    from laserline.records import RecordSet

    ck = train([str(noisy_records)], tmp_path / "m", CONFIGS["tiny"], iters=2, progress=False)
    s = RecordSet(noisy_records).sample(0)
    write_scan_file(tmp_path / "scan.json", _record_scan(s), s["gravity_cam"])
    assert cv2.imwrite(str(tmp_path / "frame.png"), s["rgb"][..., ::-1])
    fx, fy, cx, cy = (float(v) for v in s["intrinsics"][[0, 1, 0, 1], [0, 1, 2, 2]])
    r = CliRunner().invoke(main, ["predict", "--checkpoint", str(ck), "--image", str(tmp_path / "frame.png"), "--scan", str(tmp_path / "scan.json"),
                                  "--intrinsics", f"{fx!r},{fy!r},{cx!r},{cy!r}", "--out", str(tmp_path / "img")])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(main, ["predict", "--checkpoint", str(ck), "--records", str(noisy_records), "--out", str(tmp_path / "rec"), "--limit", "1"])
    assert r.exit_code == 0, r.output
    from_image = cv2.imread(str(tmp_path / "img" / "frame_depth.png"), cv2.IMREAD_UNCHANGED)
    from_records = cv2.imread(str(sorted((tmp_path / "rec").glob("*[0-9].png"))[0]), cv2.IMREAD_UNCHANGED)
    assert from_image.shape == from_records.shape == (480, 640)
    assert np.array_equal(from_image, from_records)  # same reference, same resized image: the same depth

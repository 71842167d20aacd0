"""TensorBoard events of a run: rows as scalars, a resumed run superseding the interrupted one's
tail, pictures; bf16 training on CPU; the refusals of --sync-bn on CPU and of a missing tensorboard."""

import json
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="torch is the [train] extra: pip install -e '.[train]'")
pytest.importorskip("tensorboard", reason="tensorboard is the [tensorboard] extra")

from laserline.errors import LaserlineError  # noqa: E402
from laserline.model.tensorboard_log import TensorBoardLog, event_file_name, panel_image  # noqa: E402


def _scalars(folder, tag):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(folder), size_guidance={"scalars": 0, "images": 0})
    acc.Reload()
    return acc, [(e.step, e.value) for e in acc.Scalars(tag)]


def test_a_resumed_run_supersedes_what_the_interrupted_one_logged_after_its_checkpoint(tmp_path):
    (tmp_path / "tensorboard").mkdir()
    first = TensorBoardLog(tmp_path / event_file_name(0))
    for it in range(1, 6):  # killed after logging 5, its last checkpoint at 3
        first.row({"iteration": it, "lr": 0.1, "loss": float(it), "rms": 1.0, "seconds": 9.0})
    first.close()
    resumed = TensorBoardLog(tmp_path / event_file_name(3), purge_from=4)
    for it in range(4, 7):
        resumed.row({"iteration": it, "lr": 0.1, "loss": 10.0 * it, "rms": 1.0, "val_rms": 2.0})
    resumed.image("pic", 6, np.zeros((4, 8, 3), np.uint8))
    resumed.close()
    acc, loss = _scalars(tmp_path / "tensorboard", "train/loss")
    assert loss == [(1, 1.0), (2, 2.0), (3, 3.0), (4, 40.0), (5, 50.0), (6, 60.0)]
    assert [s for s, _ in _scalars(tmp_path / "tensorboard", "val/rms")[1]] == [4, 5, 6]
    assert "train/seconds" not in acc.Tags()["scalars"] and "train/iteration" not in acc.Tags()["scalars"]
    assert [(e.step, e.width, e.height) for e in acc.Images("pic")] == [(6, 8, 4)]


def test_panel_image_lays_out_rgb_reference_prediction_truth():
    rgb = np.full((2, 3, 5, 3), 7, np.uint8)
    d = np.ones((2, 3, 5), np.float32)
    truth = d.copy()
    truth[0, 0, 0] = 0.0  # missing: black
    img = panel_image(rgb, d, d, truth, max_depth_m=2.0)
    assert img.shape == (6, 20, 3) and img.dtype == np.uint8
    assert (img[:3, :5] == 7).all() and (img[0, 15] == 0).all() and img[0, 16].any()
    assert (img[:3, 5:10] == img[:3, 10:15]).all()  # one colour scale for every depth
    with pytest.raises(ValueError, match="prediction_m"):
        panel_image(rgb, d, d[:1], truth)


def test_bf16_on_cpu_trains_and_saves_fp32_weights_and_tensorboard(tiny_records, tmp_path):
    from dataclasses import replace

    from laserline.model.checkpoint import load_checkpoint
    from laserline.model.train import CONFIGS, train

    cfg = replace(CONFIGS["tiny"], precision="bf16")
    ck = train(
        [str(tiny_records)], tmp_path / "m", cfg, iters=2, progress=False, log_every=1, tensorboard=True, image_every=1
    )
    net, meta = load_checkpoint(ck)
    assert meta.train_config.precision == "bf16" and meta.world_size == 1
    assert all(p.dtype == torch.float32 for p in net.parameters())
    rows = [json.loads(line) for line in (tmp_path / "m" / "log.jsonl").read_text().splitlines()]
    acc, loss = _scalars(tmp_path / "m" / "tensorboard", "train/loss")
    assert [s for s, _ in loss] == [r["iteration"] for r in rows] == [1, 2]
    assert len(acc.Images("train/rgb|reference|prediction|truth")) == 2
    with pytest.raises(LaserlineError, match="other options .*precision"):
        train([str(tiny_records)], tmp_path / "m", CONFIGS["tiny"], iters=4, resume=ck, progress=False)


def test_sync_bn_on_cpu_and_a_missing_tensorboard_are_one_line_refusals(tiny_records, tmp_path, monkeypatch):
    from dataclasses import replace

    from laserline.model.train import CONFIGS, train

    with pytest.raises(LaserlineError, match="--sync-bn: .*CUDA"):
        train([str(tiny_records)], tmp_path / "s", replace(CONFIGS["tiny"], sync_bn=True), iters=1, progress=False)
    for name in [m for m in sys.modules if m == "tensorboard" or m.startswith("tensorboard.")] + ["tensorboard"]:
        monkeypatch.setitem(sys.modules, name, None)  # as if the extra were not installed
    with pytest.raises(LaserlineError, match=r"--tensorboard needs the tensorboard package .*laserline\[tensorboard\]"):
        train([str(tiny_records)], tmp_path / "t", CONFIGS["tiny"], iters=1, progress=False, tensorboard=True)
    assert not (tmp_path / "s").exists() and not (tmp_path / "t").exists()

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="torch is the [train] extra: pip install -e '.[train]'")

from laserline.model.data import Augmentation, RecordsDataset, augment  # noqa: E402


def test_augmentation_keeps_image_reference_and_depth_aligned():
    h, w = 48, 64
    yy, xx = np.mgrid[0:h, 0:w]
    depth = (1.0 + xx + 100.0 * yy).astype(np.float32) / 100.0  # every pixel its own value
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[..., 0] = (xx * 4) % 256
    rgb[..., 1] = (yy * 5) % 256
    aug = Augmentation(rotation_deg=5.0, scale=(1.2, 1.2), colour=(1.0, 1.0), flip=True)
    plane = (1.0 + 0.01 * xx + 0.02 * yy).astype(np.float32)  # smooth: linear and nearest agree
    for seed in range(4):
        _, ref_p, depth_p = augment(rgb, plane, plane, aug, np.random.default_rng(seed))
        inside = depth_p > 0
        # the reference (linear) and depth (nearest) moved together and were both divided by 1.2
        assert np.max(np.abs(ref_p - depth_p)[inside]) < 0.02
        assert np.median(depth_p[inside]) * 1.2 == pytest.approx(np.median(plane), rel=0.05)
        rgb_o, _, depth_o = augment(rgb, depth, depth, aug, np.random.default_rng(seed))
        inside = depth_o > 0
        # the depth value tells where the pixel came from; the image must come from there too
        src = np.round(depth_o[inside] * 1.2 * 100.0 - 1.0).astype(int)
        sx, sy = src % 100, src // 100
        ok = (sx < w) & (sy < h)
        expect_r = (sx[ok] * 4) % 256
        got_r = rgb_o[..., 0][inside][ok]
        assert np.median(np.abs(got_r - expect_r)) <= 4


def test_dataset_reads_resized_copies(synth_set, tmp_path):
    from laserline.sources.nyu.prep import NyuPrepOptions, prep_nyu

    prep_nyu(
        synth_set / "nyu_depth_v2_labeled.mat",
        tmp_path / "r",
        NyuPrepOptions(sizes=((64, 48),), frames=(1, 2, 3)),
        progress=False,
    )
    ds = RecordsDataset([tmp_path / "r"], size="64x48", augmentation=Augmentation())
    item = ds[0]
    assert item["rgb"].shape == (3, 48, 64) and item["reference"].shape == (1, 48, 64)
    assert item["valid"].dtype == torch.bool
    lo, hi = ds.residual_range()
    assert lo < hi
    with pytest.raises(ValueError, match="no 320x256 arrays"):
        RecordsDataset([tmp_path / "r"], size="320x256")

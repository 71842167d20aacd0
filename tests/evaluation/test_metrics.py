import numpy as np
import pytest

from laserline.evaluation.metrics import (
    KITTI_PROTOCOL,
    NYU_PROTOCOL,
    EvalProtocol,
    eigen_crop_nyu,
    garg_crop,
    image_metrics,
    mean_metrics,
)

NONE = EvalProtocol("test", "none", 1e-3, 100.0)


class TestImageMetrics:
    def test_perfect_prediction(self):
        gt = np.full((4, 4), 2.0)
        m = image_metrics(gt, gt, NONE)
        assert m == {"rms": 0.0, "rel": 0.0, "log10": 0.0, "delta1": 1.0, "delta2": 1.0, "delta3": 1.0}

    def test_known_answer(self):
        gt = np.array([[1.0, 2.0, 4.0, 0.0]])  # the last pixel has no ground truth
        pred = np.array([[2.0, 2.0, 2.0, 7.0]])
        m = image_metrics(pred, gt, NONE)
        assert m["rms"] == pytest.approx(np.sqrt((1 + 0 + 4) / 3))
        assert m["rel"] == pytest.approx((1.0 + 0.0 + 0.5) / 3)
        assert m["log10"] == pytest.approx((np.log10(2) + 0 + np.log10(2)) / 3)
        # ratios 2, 1, 2: 1.25 -> 1/3; 1.5625 -> 1/3; 1.953 -> 1/3
        assert (m["delta1"], m["delta2"], m["delta3"]) == pytest.approx((1 / 3, 1 / 3, 1 / 3))
        pred[0, 0] = 1.9  # ratio 1.9 < 1.953
        assert image_metrics(pred, gt, NONE)["delta3"] == pytest.approx(2 / 3)

    def test_cap_and_clip(self):
        gt = np.array([[5.0, 50.0]])
        pred = np.array([[500.0, 1.0]])
        m = image_metrics(pred, gt, EvalProtocol("cap", "none", 1e-3, 10.0))
        assert m["rms"] == pytest.approx(5.0)  # 50 m is beyond the cap; 500 is clipped to 10

    def test_no_valid_pixel_and_bad_shapes(self):
        assert image_metrics(np.ones((2, 2)), np.zeros((2, 2)), NONE) is None
        with pytest.raises(ValueError, match="differ in shape"):
            image_metrics(np.ones((2, 2)), np.ones((3, 2)), NONE)


def test_mean_is_per_image_not_per_pixel():
    a = image_metrics(np.full((1, 1), 2.0), np.full((1, 1), 1.0), NONE)  # rel 1
    b = image_metrics(np.full((10, 10), 1.0), np.full((10, 10), 1.0), NONE)  # rel 0
    assert mean_metrics([a, b, None])["rel"] == pytest.approx(0.5)
    assert mean_metrics([a, b])["images"] == 2


def test_crops():
    nyu = eigen_crop_nyu(480, 640)
    assert nyu.sum() == (471 - 45) * (601 - 41) and nyu[45, 41] and not nyu[44, 41] and not nyu[471, 100]
    kitti = garg_crop(375, 1242)
    assert kitti[int(0.40810811 * 375), int(0.03594771 * 1242)] and not kitti[0, 0]
    assert NYU_PROTOCOL.describe() == "nyu: crop eigen_nyu, depth 0.001-10 m"
    assert KITTI_PROTOCOL.max_depth_m == 80.0


def test_height_above_floor_known_answer():
    from laserline.evaluation.sweep import height_above_floor
    from laserline.geometry.camera import PinholeCamera

    cam = PinholeCamera(100.0, 100.0, 49.5, 39.5, 100, 80)
    # upright camera 1.5 m up looking at a wall 2 m away: the pixel row v sees height 1.5 - (v - cy) / fy * 2
    h = height_above_floor(np.full((80, 100), 2.0), cam.K, np.array([0.0, 1.0, 0.0]), 1.5)
    v = np.arange(80)
    assert h[:, 10] == pytest.approx(1.5 - (v - 39.5) / 100.0 * 2.0, abs=1e-5)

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
    from laserline.geometry.camera import PinholeCamera
    from laserline.geometry.gravity import height_above_floor

    cam = PinholeCamera(100.0, 100.0, 49.5, 39.5, 100, 80)
    # upright camera 1.5 m up looking at a wall 2 m away: the pixel row v sees height 1.5 - (v - cy) / fy * 2
    h = height_above_floor(np.full((80, 100), 2.0), cam.K, np.array([0.0, 1.0, 0.0]), 1.5)
    v = np.arange(80)
    assert h[:, 10] == pytest.approx(1.5 - (v - 39.5) / 100.0 * 2.0, abs=1e-5)


class TestKittiMetrics:
    """KITTI's benchmark metrics (devkit_depth evaluate_depth.cpp), in its units."""

    def test_known_answer(self):
        from laserline.evaluation.metrics import kitti_metrics, kitti_sums

        gt = np.array([[1.0, 2.0, 4.0, 0.0]])  # the last pixel has no ground truth
        pred = np.array([[2.0, 2.0, 2.0, 7.0]])
        s = kitti_sums(pred, gt, NONE)
        assert s.pixels == 3
        m = kitti_metrics(s)
        assert m["mae"] == pytest.approx(1000.0 * (1 + 0 + 2) / 3)
        assert m["rmse"] == pytest.approx(1000.0 * np.sqrt((1 + 0 + 4) / 3))
        # 1/d - 1/d*: -0.5, 0, 0.25 (1/m) -> 1/km
        assert m["imae"] == pytest.approx(1000.0 * 0.75 / 3)
        assert m["irmse"] == pytest.approx(1000.0 * np.sqrt((0.25 + 0.0625) / 3))
        # log d* - log d: -ln 2, 0, ln 2 (mean 0)
        assert m["silog"] == pytest.approx(100.0 * np.sqrt(2 / 3) * np.log(2))
        assert m["absrel"] == pytest.approx(100.0 * (1 + 0 + 0.5) / 3)
        assert m["sqrel"] == pytest.approx(100.0 * (1 + 0 + 4 / 16) / 3)  # e^2 / d*^2, the devkit's

    def test_silog_is_scale_invariant_and_zero_for_the_truth(self):
        from laserline.evaluation.metrics import kitti_metrics, kitti_sums

        gt = np.array([[1.0, 3.0, 7.5, 20.0]])
        # the devkit's mean(g^2) - mean(g)^2 cancels to ~1e-16; its square root x 100 is ~1e-6
        assert kitti_metrics(kitti_sums(3.0 * gt, gt, NONE))["silog"] == pytest.approx(0.0, abs=1e-5)
        assert kitti_metrics(kitti_sums(3.0 * gt, gt, NONE))["absrel"] == pytest.approx(200.0)
        m = kitti_metrics(kitti_sums(gt, gt, NONE))
        assert all(v == pytest.approx(0.0, abs=1e-9) for v in m.values())

    def test_per_image_mean_and_pooled_differ_as_they_should(self):
        from laserline.evaluation.metrics import kitti_summary, kitti_sums

        a = kitti_sums(np.full((1, 1), 2.0), np.full((1, 1), 1.0), NONE)  # one pixel 1 m off
        b = kitti_sums(np.full((3, 3), 1.0), np.full((3, 3), 1.0), NONE)  # nine exact pixels
        r = kitti_summary([a, None, b])
        assert r["images"] == 2 and r["pixels"] == 10
        assert r["per_image_mean"]["mae"] == pytest.approx(500.0)  # (1000 + 0) / 2 images
        assert r["pooled"]["mae"] == pytest.approx(100.0)  # 1000 / 10 pixels
        assert r["pooled"]["rmse"] == pytest.approx(1000.0 * np.sqrt(0.1))
        with pytest.raises(ValueError, match="no image"):
            kitti_summary([None])

    def test_crop_cap_and_mask_as_the_paper_metrics(self):
        from laserline.evaluation.metrics import kitti_sums

        gt = np.array([[5.0, 50.0, 2.0]])
        pred = np.array([[500.0, 1.0, 2.0]])
        s = kitti_sums(pred, gt, EvalProtocol("cap", "none", 1e-3, 10.0), valid=np.array([[True, True, False]]))
        assert s.pixels == 1 and s.abs == pytest.approx(5.0)  # 50 m beyond the cap, pixel 3 masked, 500 clipped to 10
        assert kitti_sums(np.ones((2, 2)), np.zeros((2, 2)), NONE) is None

import numpy as np
import pytest

from laserline.geometry.floor import GUPTA_FALLBACK_HEIGHT_M, estimate_floor


def plane(z, n, rng, extent=2.0):
    xy = rng.uniform(-extent, extent, (n, 2)) + [3.0, 0.0]
    return np.c_[xy, np.full(n, z)]


class TestEstimateFloor:
    def test_lowest_plane_wins_over_a_bigger_table(self):
        rng = np.random.default_rng(0)
        floor, table = plane(-1.45, 3000, rng), plane(-0.70, 20000, rng)
        wall = np.c_[np.full(5000, 4.0), rng.uniform(-2, 2, 5000), rng.uniform(-1.45, 1.2, 5000)]
        P = np.vstack([floor, table, wall])
        up = np.r_[np.ones(len(floor) + len(table)), np.zeros(len(wall))]
        est = estimate_floor(P, up)
        assert est.rule == "dominant_plane"
        assert est.camera_height_m == pytest.approx(1.45, abs=1e-6)

    def test_plane_fit_absorbs_a_small_gravity_tilt(self):
        rng = np.random.default_rng(1)
        P = plane(-1.3, 20000, rng, extent=3.0)
        a = np.radians(1.0)
        R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
        est = estimate_floor(P @ R.T, np.ones(len(P)))
        assert est.camera_height_m == pytest.approx(1.3, abs=2e-3)

    def test_given_height_is_used(self):
        est = estimate_floor(np.zeros((0, 3)), np.zeros(0), camera_height_m=1.1)
        assert (est.rule, est.camera_height_m, est.confidence) == ("given", 1.1, 1.0)

    def test_no_floor_in_view_falls_back_and_flags(self):
        rng = np.random.default_rng(2)
        wall = np.c_[np.full(5000, 2.0), rng.uniform(-1, 1, 5000), rng.uniform(-0.5, 0.5, 5000)]
        est = estimate_floor(wall, np.zeros(len(wall)))
        assert est.rule == "gupta_default" and est.camera_height_m == GUPTA_FALLBACK_HEIGHT_M
        assert "no_floor_in_view" in est.flags and est.confidence == 0.0

    def test_bed_top_close_under_the_camera_is_not_the_floor(self):
        rng = np.random.default_rng(3)
        bed = plane(-0.6, 20000, rng)
        est = estimate_floor(bed, np.ones(len(bed)))
        assert "floor_plane_too_high" in est.flags and est.rule != "dominant_plane"

    def test_mismatched_lengths_raise(self):
        with pytest.raises(ValueError, match="same length"):
            estimate_floor(np.zeros((3, 3)), np.zeros(2))

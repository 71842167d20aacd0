"""laserline.geometry.velodyne on synthetic sweeps with exact rings (the real fixture frame is
tested in tests/sources/kitti/test_reader.py)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from laserline.geometry.scan import scan_from_points
from laserline.geometry.velodyne import (
    COLLAPSE_RULES,
    band_mask,
    polar_angles_deg,
    project_to_depth,
    recover_rings,
    ring_nearest_polar,
    scan_from_ring,
)


def on_cone(polar_deg, azimuth_rad, range_m) -> np.ndarray:
    """(N, 3) points at the given polar angles (from +z), azimuths (from +x, counter-clockwise)
    and ranges (3D distance)."""
    p = np.radians(polar_deg)
    a = np.asarray(azimuth_rad, float)
    r = np.asarray(range_m, float)
    return np.stack([r * np.sin(p) * np.cos(a), r * np.sin(p) * np.sin(a), r * np.cos(p) + 0 * a], axis=-1)


def sweep(polars_deg, per_ring=720, first_start_rad=0.4, rng=None, dropout=0.0):
    """A sweep as the Velodyne stores it: ring after ring, each one counter-clockwise turn
    from -pi to pi (the first a partial turn from first_start_rad). Returns (points, ring of
    each point)."""
    rng = rng or np.random.default_rng(0)
    pts, rings = [], []
    for k, polar in enumerate(polars_deg):
        az = -np.pi + (np.arange(per_ring) + 0.5) * 2 * np.pi / per_ring
        if k == 0:
            az = az[az >= first_start_rad]
        az = az + rng.uniform(-0.2, 0.2, len(az)) * 2 * np.pi / per_ring  # firing jitter
        keep = rng.random(len(az)) >= dropout
        az = az[keep]
        pts.append(on_cone(np.full(len(az), polar), az, rng.uniform(2.0, 60.0, len(az))))
        rings.append(np.full(len(az), k))
    return np.concatenate(pts), np.concatenate(rings)


HDL64_POLARS = 90.0 + np.linspace(-2.0, 24.9, 64)  # top ring 88 deg, then down to 114.9 deg


class TestPolarAnglesDeg:
    def test_known_answers(self):
        pts = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, 0, -2.0], [1.0, 0, 1.0], [0, -3.0, -3.0 * np.sqrt(3)]])
        np.testing.assert_allclose(polar_angles_deg(pts), [90.0, 0.0, 180.0, 45.0, 150.0], atol=1e-12)

    def test_extra_columns_are_ignored_and_the_origin_has_none(self):
        pts = np.array([[1.0, 0, 1.0, 0.7], [0, 0, 0, 0.1]])  # x, y, z, reflectance
        out = polar_angles_deg(pts)
        assert out.shape == (2,) and out[0] == pytest.approx(45.0) and np.isnan(out[1])

    @settings(max_examples=30, deadline=None, derandomize=True, database=None)
    @given(st.floats(0.5, 179.5), st.floats(-np.pi, np.pi), st.floats(0.1, 100.0), st.floats(-np.pi, np.pi))
    def test_invariant_under_range_and_turns_about_z(self, polar, az, r, turn):
        p = on_cone([polar], [az], [r])
        q = on_cone([polar], [az + turn], [2.5 * r])
        assert polar_angles_deg(p)[0] == pytest.approx(polar, abs=1e-9)
        assert polar_angles_deg(q)[0] == pytest.approx(polar, abs=1e-9)


class TestBandMask:
    def test_the_papers_band_88_pm_2(self):
        polars = np.array([85.0, 85.99, 86.01, 87.0, 88.0, 89.99, 90.01, 92.0])
        pts = on_cone(polars, np.linspace(-3, 3, len(polars)), np.linspace(3, 50, len(polars)))
        np.testing.assert_array_equal(band_mask(pts), [False, False, True, True, True, True, False, False])

    def test_other_centre_and_width(self):
        polars = np.array([89.4, 89.6, 90.0, 90.4, 90.6])
        pts = on_cone(polars, np.zeros(5), np.full(5, 10.0))
        np.testing.assert_array_equal(band_mask(pts, 90.0, 0.5), [False, True, True, True, False])

    def test_shape_and_dtype(self):
        pts, _ = sweep(HDL64_POLARS[:4], per_ring=50)
        m = band_mask(pts)
        assert m.shape == (len(pts),) and m.dtype == bool
        # rings at 88.0 and 88.43 deg in, 88.85 in, 89.28 in, all of the first four
        assert m.all()


class TestRecoverRings:
    def test_known_rings_with_a_partial_first_turn(self):
        pts, truth = sweep(HDL64_POLARS, per_ring=200, first_start_rad=1.0)
        np.testing.assert_array_equal(recover_rings(pts), truth)

    @settings(max_examples=20, deadline=None, derandomize=True, database=None)
    @given(
        seed=st.integers(0, 2**31 - 1),
        rings=st.integers(1, 12),
        per_ring=st.integers(20, 400),
        start=st.floats(-np.pi, 2.5),
        dropout=st.floats(0.0, 0.3),
    )
    def test_rings_survive_dropouts_and_ranges(self, seed, rings, per_ring, start, dropout):
        rng = np.random.default_rng(seed)
        polars = rng.uniform(80.0, 115.0, rings)
        pts, truth = sweep(polars, per_ring, start, rng, dropout)
        az = np.arctan2(pts[:, 1], pts[:, 0])
        last = np.array([az[truth == k][-1] for k in np.unique(truth)])
        first = np.array([az[truth == k][0] for k in np.unique(truth)])
        # the rule's premise: every ring present, and each turn's last return more than pi past
        # the next turn's first (dropouts of a whole quarter turn at a ring's end break it)
        assume(len(np.unique(truth)) == rings and np.all(last[:-1] - first[1:] > np.pi))
        got = recover_rings(pts)
        assert got.shape == truth.shape and got.dtype == np.int64
        np.testing.assert_array_equal(got, truth - truth[0])
        # only the azimuth matters: moving points along their rays changes nothing
        np.testing.assert_array_equal(recover_rings(pts * rng.uniform(0.1, 3.0, (len(pts), 1))), got)

    def test_one_point_is_ring_zero(self):
        np.testing.assert_array_equal(recover_rings(np.array([[1.0, 2.0, 0.1]])), [0])

    def test_no_points_no_rings(self):
        assert recover_rings(np.zeros((0, 3))).shape == (0,)


class TestRingNearestPolar:
    def test_known_answer(self):
        pts, rings = sweep([86.6, 87.4, 88.3, 89.1], per_ring=300)
        assert ring_nearest_polar(pts, rings) == 2
        assert ring_nearest_polar(pts, rings, 87.0) in (0, 1)  # 0.4 deg from both: either is right
        assert ring_nearest_polar(pts, rings, 87.3) == 1
        assert ring_nearest_polar(pts, rings, 95.0) == 3

    def test_median_not_mean(self):
        # ring 1 holds strays far below (a third of its points): its mean is 2.8 deg off, its
        # median on 88.1; ring 0 at 88.5
        pts0 = on_cone(np.full(100, 88.5), np.linspace(-3, 3, 100), np.full(100, 10.0))
        polar1 = np.r_[np.full(70, 88.1), np.full(30, 98.0)]
        pts1 = on_cone(polar1, np.linspace(-3, 3, 100), np.full(100, 10.0))
        pts, rings = np.vstack([pts0, pts1]), np.r_[np.zeros(100, int), np.ones(100, int)]
        assert ring_nearest_polar(pts, rings, 88.0) == 1

    def test_mask_limits_the_points_considered(self):
        pts, rings = sweep([86.6, 87.4, 88.3], per_ring=300)
        mask = rings != 2  # ring 2 (nearest 88) out of the band
        assert ring_nearest_polar(pts, rings, 88.0, mask) == 1

    def test_empty_band_raises(self):
        pts, rings = sweep([88.0], per_ring=20)
        with pytest.raises(ValueError, match="no points in the band"):
            ring_nearest_polar(pts, rings, 88.0, np.zeros(len(pts), bool))


def level_points(xy, z=-1.0):
    xy = np.asarray(xy, float)
    return np.c_[xy, np.full(len(xy), z)]


class TestScanFromRing:
    def test_wall_known_answer(self):
        # a wall x = 5 m, sampled every 0.08 deg from -60 to 60 deg (the ring's stored order)
        a = np.radians(np.arange(-60.0, 60.0 + 1e-9, 0.08))
        pts = level_points(5.0 * np.c_[np.ones_like(a), np.tan(a)], z=-1.2)
        count = 3600
        s = scan_from_ring(pts, np.zeros(3), -np.pi, 2 * np.pi / count, count, height_m=1.73)
        theta = s.angles_rad
        inside = np.abs(theta) <= np.radians(59.99)
        # collinear points: the cast polyline is the wall itself, exact at every bin's bearing
        np.testing.assert_allclose(s.ranges_m[inside], 5.0 / np.cos(theta[inside]), rtol=1e-12)
        assert np.isnan(s.ranges_m[np.abs(theta) > np.radians(60.01)]).all()
        assert s.full_circle and s.height_m == 1.73

    def test_beats_binning_on_a_grazing_facade(self):
        # a facade 3 m to the left, seen ahead at a grazing angle: binning points 0.1 deg apart
        # into 0.2 deg bins is off by decimetres, the cast polyline is exact
        a = np.radians(np.arange(5.0, 30.0, 0.1))
        pts = level_points(np.c_[3.0 / np.tan(a), np.full_like(a, 3.0)])
        count = 1800
        ring = scan_from_ring(pts, np.zeros(3), -np.pi, 2 * np.pi / count, count)
        near = scan_from_points(pts, np.zeros(3), -np.pi, 2 * np.pi / count, count)
        th = ring.angles_rad
        sel = (th > np.radians(6)) & (th < np.radians(29))
        truth = 3.0 / np.sin(th[sel])
        assert np.abs(ring.ranges_m[sel] - truth).max() < 1e-9
        assert np.nanmax(np.abs(near.ranges_m[sel] - truth)) > 0.1

    def test_gaps_are_not_joined(self):
        a = np.radians(np.r_[np.arange(-20.0, 10.0, 0.1), np.arange(12.0, 20.0, 0.1)])  # a 2 deg gap
        pts = level_points(4.0 * np.c_[np.cos(a), np.sin(a)])
        s = scan_from_ring(pts, np.zeros(3), -np.pi, np.radians(0.5), 720)
        th = np.degrees(s.angles_rad)
        assert np.isnan(s.ranges_m[(th > 10.0) & (th < 12.0)]).all()
        ok = ((th >= -19.9) & (th <= 9.8)) | ((th >= 12.1) & (th <= 19.8))
        np.testing.assert_allclose(s.ranges_m[ok], 4.0, atol=4.0 * (1 - np.cos(np.radians(0.05))) + 1e-12)
        # with a gap threshold above 2 deg the chord across it is cast
        joined = scan_from_ring(pts, np.zeros(3), -np.pi, np.radians(0.5), 720, max_gap_rad=np.radians(2.5))
        assert np.isfinite(joined.ranges_m[(th > 10.0) & (th < 12.0)]).all()

    def test_occlusion_steps_are_not_joined(self):
        # a car 5 m away on the right, the wall behind it at 10 m on the left: neighbouring
        # returns 0.2 deg apart (no gap) but 100 % apart in range; the bin at 0 deg between
        a = np.radians(np.r_[np.arange(-10.0, -0.05, 0.1), np.arange(0.1, 10.0, 0.1)])  # 0.2 deg apart at 0
        r = np.where(a < 0, 5.0, 10.0)
        pts = level_points(r[:, None] * np.c_[np.cos(a), np.sin(a)])
        s = scan_from_ring(pts, np.zeros(3), -np.pi, np.radians(0.2), 1800)
        th = np.degrees(s.angles_rad)
        assert np.isnan(s.ranges_m[np.abs(th) < 1e-6]).all()  # between the two sides: no chord
        np.testing.assert_allclose(s.ranges_m[(th > -9.9) & (th < -0.2)], 5.0, rtol=1e-5)
        np.testing.assert_allclose(s.ranges_m[(th > 0.5) & (th < 9.9)], 10.0, rtol=1e-5)
        joined = scan_from_ring(pts, np.zeros(3), -np.pi, np.radians(0.2), 1800, max_jump=2.0)
        assert np.isfinite(joined.ranges_m[np.abs(th) < 1e-6]).all()

    def test_ranges_from_an_off_centre_origin(self):
        origin = np.array([-0.27, 0.1, 0.07])
        a = np.radians(np.arange(-179.95, 180.0, 0.1))
        pts = np.c_[origin[:2] + 4.0 * np.c_[np.cos(a), np.sin(a)], np.zeros_like(a)]
        s = scan_from_ring(pts, origin, -np.pi, np.radians(1.0), 360)
        ok = np.isfinite(s.ranges_m)
        assert ok.sum() >= 358  # the wrap from the last point to the first is not joined
        np.testing.assert_allclose(s.ranges_m[ok], 4.0, atol=4.0 * (1 - np.cos(np.radians(0.05))) + 1e-12)


class TestProjectToDepth:
    # camera 2 looking along the Velodyne's x: cam x = -velo y, cam y = -velo z, cam z = velo x
    K = np.array([[100.0, 0.0, 50.0], [0.0, 100.0, 40.0], [0.0, 0.0, 1.0]])
    T = np.array([[0.0, -1.0, 0.0, 0.06], [0.0, 0.0, -1.0, -0.08], [1.0, 0.0, 0.0, -0.27]])
    P = K @ T

    def test_known_pixels_by_hand(self):
        pts = np.array(
            [
                [10.27, 0.06, -0.08],  # cam (0, 0, 10): principal point (50, 40)
                [10.27, -0.94, 0.42],  # cam (1, -0.5, 10): u = 100 * 0.1 + 50 = 60, v = 100 * -0.05 + 40 = 35
                [5.27, 0.06 - 0.5, -0.08 - 0.25],  # cam (0.5, 0.25, 5): (60, 45)
            ]
        )
        d = project_to_depth(pts, self.P, 100, 80)
        assert d.shape == (80, 100) and d.dtype == np.float32
        assert d[40, 50] == pytest.approx(10.0) and d[35, 60] == pytest.approx(10.0) and d[45, 60] == pytest.approx(5.0)
        assert (d > 0).sum() == 3

    def test_rounding_to_the_nearest_pixel(self):
        # cam x / z = 0.004 -> u = 50.4 -> 50; 0.006 -> 50.6 -> 51
        pts = np.array([[10.27, 0.06 - 0.04, -0.08], [20.27, 0.06 - 0.12, 0.0]])
        d = project_to_depth(pts, self.P, 100, 80)
        assert d[40, 50] == pytest.approx(10.0)  # u 50.4, v 40
        assert d[40, 51] == pytest.approx(20.0)  # u 50.6, v = 40 - 0.4 = 39.6 -> 40
        assert (d > 0).sum() == 2

    def test_nearest_point_wins_whatever_the_order(self):
        centre = np.array([0.27, 0.06, -0.08])  # the camera centre in the Velodyne frame: -R^T t
        ray = np.array([1.0, -0.1, 0.05])
        pts = np.array([centre + s * ray for s in (12.0, 4.0, 30.0, 7.0)])  # one pixel's ray
        for order in ([0, 1, 2, 3], [2, 3, 1, 0], [1, 0, 3, 2]):
            d = project_to_depth(pts[order], self.P, 100, 80)
            assert (d > 0).sum() == 1
            z = (self.T[:, :3] @ pts[1] + self.T[:, 3])[2]
            assert d.max() == pytest.approx(z, rel=1e-6)

    def test_points_behind_and_outside_are_dropped(self):
        pts = np.array(
            [
                [-5.0, 0.0, 0.0],  # behind the camera: would project into the image if kept
                [0.27, 0.06, -0.08],  # at the camera centre: depth 0
                [10.27, 10.0, 0.0],  # far left: u < 0
                [10.27, 0.06, -5.0],  # far down: v >= 80
                [10.27, 0.06, -0.08],  # the one inside
            ]
        )
        d = project_to_depth(np.c_[pts, np.ones(5)], self.P, 100, 80)  # with a reflectance column
        assert (d > 0).sum() == 1 and d[40, 50] == pytest.approx(10.0)

    def test_no_points_no_depth(self):
        d = project_to_depth(np.zeros((0, 3)), self.P, 100, 80)
        assert d.shape == (80, 100) and not d.any()


def test_collapse_rules():
    assert COLLAPSE_RULES == ("ring", "nearest", "median")
    pts = level_points([[3.0, 0.0]])
    for rule in COLLAPSE_RULES[1:]:  # "ring" is scan_from_ring's, not a binning rule
        assert scan_from_points(pts, np.zeros(3), -np.pi, np.radians(1.0), 360, rule).valid_count == 1

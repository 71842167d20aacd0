import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from laserline.geometry.camera import PinholeCamera
from laserline.geometry.gravity import R_level_cam_from_gravity
from laserline.geometry.scan import (
    LaserScan,
    NoReturnsError,
    SensorModel,
    apply_sensor_noise,
    beam_angles,
    filter_scan,
    plane_crossings,
    scan_from_points,
    scan_from_segments,
    simulate_scan_from_depth,
)

from .helpers import box_room_depth, rotation

CAM = PinholeCamera(260.0, 260.0, 159.5, 119.5, 320, 240)


class TestBeamAngles:
    def test_paper_sensor_is_symmetric_about_forward(self):
        a0, inc, n = beam_angles(SensorModel())
        assert n == 721 and inc == pytest.approx(np.radians(0.25))
        assert a0 + inc * (n - 1) / 2 == pytest.approx(0.0)

    def test_full_circle_has_no_duplicate_beam(self):
        a0, inc, n = beam_angles(SensorModel(fov_deg=360, resolution_deg=1.0))
        assert n == 360 and a0 == pytest.approx(-np.pi) and inc * n == pytest.approx(2 * np.pi)


class TestSimulateFromDepth:
    def test_box_room_ranges_match_the_walls(self):
        pos = np.array([1.0, 2.0, 1.4])
        R = rotation(-30, 5)
        depth = box_room_depth(CAM, R, pos, (5.0, 4.0, 2.8))
        g = R.T @ np.array([0.0, 0.0, -1.0])
        R_lc = R_level_cam_from_gravity(g)
        points = CAM.back_project(depth) @ R_lc.T
        scan = simulate_scan_from_depth(points, depth > 0, 1.4, 0.8, SensorModel())
        ok = np.isfinite(scan.ranges_m)
        assert ok.sum() > 50
        # the camera looks along world +x, so level +x is world +x and the far wall is x = 5
        theta = scan.angles_rad[ok]
        R_wl = R @ R_lc.T
        dirs = np.stack([np.cos(theta), np.sin(theta), 0 * theta], -1) @ R_wl.T
        t = np.min(
            np.where(dirs[:, :2] != 0, (np.where(dirs[:, :2] > 0, [5.0, 4.0], 0.0) - pos[:2]) / dirs[:, :2], np.inf),
            axis=1,
        )
        err = np.abs(scan.ranges_m[ok] - t)
        assert np.median(err) < 1e-9  # exact on the walls' planes
        assert err.max() < 5e-3  # the depth map's triangles cut the room's corners by a chord

    def test_plane_out_of_view_gives_no_returns(self):
        depth = np.full((CAM.height, CAM.width), 3.0)
        points = CAM.back_project(depth) @ R_level_cam_from_gravity([0, 1, 0]).T
        scan = simulate_scan_from_depth(points, np.ones(depth.shape, bool), 10.0, 0.5, SensorModel())
        assert scan.valid_count == 0
        with pytest.raises(NoReturnsError):
            filter_scan(scan)

    def test_occlusion_edges_are_not_surfaces(self):
        # two fronto-parallel planes at 2 m (left half) and 4 m (right half): nothing in between
        depth = np.full((CAM.height, CAM.width), 4.0)
        depth[:, : CAM.width // 2] = 2.0
        points = CAM.back_project(depth) @ R_level_cam_from_gravity([0, 1, 0]).T
        segs = plane_crossings(points, np.ones(depth.shape, bool), -0.2)
        x = segs[..., 0]
        assert np.all((np.abs(x - 2.0) < 1e-9) | (np.abs(x - 4.0) < 1e-9))

    def test_segments_are_those_of_every_triangle_cut_with_holes_and_non_finite_points(self):
        # a bumpy 14 x 17 surface, some pixels invalid, some points NaN or infinite: the segments
        # are exactly those of a triangle-by-triangle cut (all three corners usable, not grazing,
        # one corner on its own side of z = 0), triangle type by type, cells in row order
        rng = np.random.default_rng(3)
        H, W = 14, 17
        v, u = np.mgrid[0:H, 0:W].astype(float)
        P = np.stack(
            [
                3.0 + 0.3 * rng.standard_normal((H, W)),
                u * 0.1 - 0.8,
                v * 0.02 - 0.14 + 0.08 * rng.standard_normal((H, W)),
            ],
            -1,
        )
        valid = rng.random((H, W)) > 0.15
        P[rng.random((H, W)) < 0.05] = np.nan
        P[2, 3, 1] = np.inf
        P[9, 4, 2] = -np.inf
        P[6, 6, 2] = 0.0  # a corner exactly on the plane counts as above it
        ok = valid & np.isfinite(P).all(-1)
        want = []
        for tri in (((0, 0), (0, 1), (1, 0)), ((0, 1), (1, 1), (1, 0))):
            for r in range(H - 1):
                for c in range(W - 1):
                    idx = [(r + dr, c + dc) for dr, dc in tri]
                    if not all(ok[i] for i in idx):
                        continue
                    p = np.array([P[i] for i in idx])
                    n = np.cross(p[1] - p[0], p[2] - p[0])
                    m = p.mean(0)
                    if not abs(n @ m) / (np.linalg.norm(n) * np.linalg.norm(m)) > np.cos(np.radians(85.0)):
                        continue
                    neg = p[:, 2] < 0
                    if neg.all() or not neg.any():
                        continue
                    lone = int(np.flatnonzero(neg)[0] if neg.sum() == 1 else np.flatnonzero(~neg)[0])
                    ends = [
                        p[lone, :2] + p[lone, 2] / (p[lone, 2] - p[o, 2]) * (p[o, :2] - p[lone, :2])
                        for o in ((lone + 1) % 3, (lone + 2) % 3)
                    ]
                    want.append(ends)
        got = plane_crossings(P, valid, 0.0)
        assert len(want) > 20
        np.testing.assert_allclose(got, np.array(want), rtol=0, atol=1e-12)


class TestScanFromSegments:
    def test_nearest_segment_wins(self):
        segs = np.array([[[2.0, -1.0], [2.0, 1.0]], [[1.0, -0.1], [1.0, 0.1]]])
        r = scan_from_segments(segs, np.zeros(2), -0.2, 0.1, 5)
        assert r[2] == pytest.approx(1.0)  # bearing 0: the near short segment
        assert r[0] == pytest.approx(2.0 / np.cos(0.2))  # bearing -0.2: only the far one


class TestSensorNoise:
    def test_limits_noise_and_dropout(self):
        rng = np.random.default_rng(0)
        r = np.full(20000, 3.0)
        s = SensorModel(max_range_m=5.0, range_noise_m=0.02, dropout=0.1)
        out = apply_sensor_noise(r, s, rng)
        assert np.isnan(out).mean() == pytest.approx(0.1, abs=0.01)
        assert np.nanstd(out) == pytest.approx(0.02, rel=0.05)
        assert np.isnan(apply_sensor_noise(np.array([6.0]), s, rng)).all()

    @pytest.mark.parametrize(
        "fields,problem",
        [
            ({"fov_deg": 400}, "fov_deg 400 is not in"),
            ({"fov_deg": float("nan")}, "fov_deg nan"),
            ({"resolution_deg": 1e-9}, "resolution_deg 1e-09 is not in"),
            ({"resolution_deg": float("nan")}, "resolution_deg nan"),
            ({"max_range_m": float("inf")}, "range 0.05..inf"),
            ({"range_noise_m": -1.0}, "range_noise_m -1.0"),
            ({"dropout": 1.0}, "dropout 1.0"),
        ],
    )
    def test_bad_sensor_raises_naming_the_field(self, fields, problem):
        with pytest.raises(ValueError, match=problem):
            SensorModel(**fields)


class TestFilterScan:
    def scan(self, ranges, full=False):
        return LaserScan(0.0, 0.1, np.asarray(ranges, float), np.zeros(3), 0.8, full)

    def test_median_removes_a_spike(self):
        out = filter_scan(self.scan([2, 2, 9, 2, 2]), median_window=5)
        assert out.ranges_m == pytest.approx([2, 2, 2, 2, 2])

    def test_linear_interpolation_across_gaps_and_edges_held(self):
        out = filter_scan(self.scan([np.nan, 1.0, np.nan, np.nan, 4.0, np.nan]), median_window=1)
        assert out.ranges_m == pytest.approx([1.0, 1.0, 2.0, 3.0, 4.0, 4.0])

    def test_full_circle_interpolates_across_the_wrap(self):
        out = filter_scan(self.scan([2.0, np.nan, np.nan, 4.0, np.nan], full=True), median_window=1)
        assert out.ranges_m[4] == pytest.approx(3.0)

    def test_full_circle_median_wraps(self):
        r = np.full(12, 2.0)
        r[0], r[11] = 9.0, 2.5  # a spike at the wrap: its window holds beams 10, 11, 0, 1, 2
        out = filter_scan(self.scan(r, full=True), median_window=5)
        assert out.ranges_m[0] == pytest.approx(2.0)

    def test_even_window_raises(self):
        with pytest.raises(ValueError, match="odd"):
            filter_scan(self.scan([1.0, 2.0]), median_window=4)

    @settings(max_examples=300, deadline=None)
    @given(
        st.lists(
            st.one_of(st.none(), st.floats(0.05, 60.0), st.sampled_from([1.0, 2.5, 2.5000001])), min_size=1, max_size=60
        ),
        st.sampled_from([1, 3, 5, 7]),
        st.booleans(),
    )
    def test_the_median_is_numpys_nanmedian_bit_for_bit(self, values, window, full):
        """Ties, even counts of returns in a window, empty windows, the wrap: np.nanmedian of each
        return's window (the filter before issue 23 called it) then the interpolation, to the bit."""
        import warnings

        r = np.array([np.nan if v is None else v for v in values], float)
        half = window // 2
        padded = np.pad(r, half, mode="wrap") if full else np.pad(r, half, constant_values=np.nan)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            want = np.nanmedian(np.lib.stride_tricks.sliding_window_view(padded, window), axis=1)
        want = np.where(np.isfinite(r), want, np.nan)
        if not np.isfinite(r).any():
            return
        idx, good = np.arange(len(r)), np.isfinite(want)
        want = np.interp(idx, idx[good], want[good], period=len(r) if full else None)
        got = filter_scan(self.scan(r, full), median_window=window).ranges_m
        assert np.array_equal(got, want)


def level_points(xy, z=-1.0):
    xy = np.asarray(xy, float)
    return np.c_[xy, np.full(len(xy), z)]


class TestScanFromPoints:
    def test_nearest_and_median_known_answers(self):
        inc = np.radians(1.0)
        count = 10  # partial: bins at 0 .. 9 deg
        pts = level_points(
            [
                r * np.array([np.cos(a), np.sin(a)])
                for r, a in [
                    (2.0, 0.0),
                    (3.0, 0.2 * inc),
                    (7.0, -0.3 * inc),  # bin 0: 2, 3, 7
                    (4.0, 3 * inc),
                    (2.0, 3.4 * inc),  # bin 3: 4, 2
                    (5.0, 9.1 * inc),
                ]
            ]
        )  # bin 9: 5
        near = scan_from_points(pts, np.zeros(3), 0.0, inc, count, "nearest", 0.8)
        med = scan_from_points(pts, np.zeros(3), 0.0, inc, count, "median", 0.8)
        want_near = np.full(count, np.nan)
        want_near[[0, 3, 9]] = [2.0, 2.0, 5.0]
        want_med = np.full(count, np.nan)
        want_med[[0, 3, 9]] = [3.0, 3.0, 5.0]
        np.testing.assert_allclose(near.ranges_m, want_near)
        np.testing.assert_allclose(med.ranges_m, want_med)
        assert not near.full_circle and near.height_m == 0.8 and near.angle_increment_rad == inc

    def test_bins_are_centred_on_their_bearing(self):
        inc = np.radians(2.0)
        a = np.radians(10.0) + np.array([0.45, 0.55]) * inc  # either side of the half between bins 5 and 6
        pts = level_points(np.c_[np.cos(a), np.sin(a)] * [[3.0], [4.0]])
        s = scan_from_points(pts, np.zeros(3), 0.0, inc, 20)
        assert s.ranges_m[5] == pytest.approx(3.0) and s.ranges_m[6] == pytest.approx(4.0)
        assert np.isnan(np.delete(s.ranges_m, [5, 6])).all()

    def test_ranges_are_horizontal_distances_from_the_origin(self):
        origin = np.array([-0.27, 0.05, 0.07])
        a = np.radians([-30.0, 0.0, 45.0])
        xy = origin[:2] + 6.0 * np.c_[np.cos(a), np.sin(a)]
        pts = np.c_[xy, [3.0, -2.0, 0.5]]  # heights do not count
        s = scan_from_points(pts, origin, -np.pi, 2 * np.pi / 360, 360)
        assert s.full_circle
        np.testing.assert_allclose(s.ranges_m[[150, 180, 225]], 6.0)
        assert np.isfinite(s.ranges_m).sum() == 3
        np.testing.assert_array_equal(s.origin_level, origin)

    def test_full_circle_wraps_and_partial_drops(self):
        near_pi = np.array([[-5.0, 1e-6, 0.0], [-5.0, -1e-6, 0.0]])  # bearings +-pi
        full = scan_from_points(near_pi, np.zeros(3), -np.pi, 2 * np.pi / 8, 8)
        assert full.ranges_m[0] == pytest.approx(5.0) and np.isnan(full.ranges_m[1:]).all()
        part = scan_from_points(near_pi, np.zeros(3), -np.pi / 2, np.pi / 8, 9)  # -90 .. 90 deg
        assert np.isnan(part.ranges_m).all() and not part.full_circle

    @settings(max_examples=25, deadline=None, derandomize=True, database=None)
    @given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 300), rule=st.sampled_from(["nearest", "median"]))
    def test_invariant_under_point_order(self, seed, n, rule):
        rng = np.random.default_rng(seed)
        pts = np.c_[rng.uniform(-20, 20, (n, 2)), rng.uniform(-2, 2, n)]
        a = scan_from_points(pts, np.zeros(3), -np.pi, np.radians(1.0), 360, rule)
        b = scan_from_points(pts[rng.permutation(n)], np.zeros(3), -np.pi, np.radians(1.0), 360, rule)
        np.testing.assert_array_equal(a.ranges_m, b.ranges_m)
        if rule == "nearest":  # and never farther than the median
            m = scan_from_points(pts, np.zeros(3), -np.pi, np.radians(1.0), 360, "median")
            ok = np.isfinite(a.ranges_m)
            np.testing.assert_array_equal(ok, np.isfinite(m.ranges_m))
            assert np.all(a.ranges_m[ok] <= m.ranges_m[ok])

    @pytest.mark.parametrize("rule", ["ring", "mean", ""])
    def test_bad_rule_raises(self, rule):
        with pytest.raises(ValueError, match="rule must be"):
            scan_from_points(np.zeros((1, 3)) + 1, np.zeros(3), -np.pi, 0.1, 10, rule)

    def test_half_way_bearing_goes_to_the_upper_bin(self):
        # bearing pi/4 = exactly 0.5 increments of pi/2 past 0 (exact in binary)
        s = scan_from_points(np.array([[1.0, 1.0, 0.0]]), np.zeros(3), 0.0, np.pi / 2, 4)
        assert np.isfinite(s.ranges_m[1])

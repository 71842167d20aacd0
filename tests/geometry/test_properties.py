"""Property tests (hypothesis) of geometry invariants, each against an independent computation.

- render_reference_depth against a float64 brute force over every chord and edge arc, at random
  gravity (within 30 deg of down), laser origins on and off the camera's vertical axis, scans
  partial and full-circle; and the render / back-project round trip.
- the off-axis render's two ways to a pixel's bin, by rows (over the view's bins alone) and by each
  pixel's bearing (over every bin): the same depths, bit for bit, in views of any heading, tilt,
  roll and width.
- gupta_normals: normals turn with the camera (world normals of a piecewise planar room do not
  depend on the camera's orientation).
- gravity (gupta_gravity, estimate_gravity) under a horizontal image flip.

Every example is drawn by a seeded, derandomised hypothesis run, so CI sees the same cases.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from laserline.geometry import reference
from laserline.geometry.camera import PinholeCamera
from laserline.geometry.gravity import (
    R_level_cam_from_gravity,
    angle_between_deg,
    estimate_gravity,
    gupta_gravity,
)
from laserline.geometry.normals import gupta_normals
from laserline.geometry.reference import render_reference_depth
from laserline.geometry.scan import LaserScan


def _settings(n: int):
    return settings(
        max_examples=n, deadline=None, derandomize=True, database=None, suppress_health_check=[HealthCheck.too_slow]
    )


MIN_D, MAX_D = 0.01, 200.0  # wide clip range, so that clipping hides no error
W, H = 40, 30


# --- random poses, cameras, scans ----------------------------------------------------------------


def gravity_near_down(tilt_deg: float, azimuth_rad: float) -> np.ndarray:
    """A unit gravity tilt_deg away from the camera's down axis (0, 1, 0), towards azimuth."""
    t = np.radians(tilt_deg)
    return np.array([np.sin(t) * np.cos(azimuth_rad), np.cos(t), np.sin(t) * np.sin(azimuth_rad)])


poses = st.builds(gravity_near_down, st.floats(0.0, 30.0), st.floats(0.0, 2 * np.pi))
small_cameras = st.builds(
    lambda f, aspect, dcx, dcy: PinholeCamera(f, f * aspect, (W - 1) / 2 + dcx, (H - 1) / 2 + dcy, W, H),
    st.floats(18.0, 45.0),
    st.floats(0.9, 1.1),
    st.floats(-4.0, 4.0),
    st.floats(-3.0, 3.0),
)


def make_ranges(rng: np.random.Generator, n: int, kind: str) -> np.ndarray:
    """Positive ranges (0.6 .. 30 m) of three shapes: a smooth room, jagged clutter, steps."""
    i = np.arange(n)
    if kind == "smooth":
        r = rng.uniform(2, 8) + rng.uniform(0, 1.5) * np.sin(i * rng.uniform(0.005, 0.2) + rng.uniform(0, 6))
        return r + rng.uniform(-0.02, 0.02, n)
    if kind == "jagged":  # clutter: +-50 % about a wall 1 .. 20 m away
        return rng.uniform(1, 20) * rng.uniform(0.5, 1.5, n) + 0.1
    r = np.full(n, rng.uniform(3, 25))  # "steps": a far wall with a few near objects in front
    for _ in range(int(rng.integers(1, 4))):
        k = int(rng.integers(0, n))
        r[k : k + int(rng.integers(1, max(2, n // 8)))] = rng.uniform(0.6, 3.0)
    return r


@st.composite
def scans(draw, off_axis: bool):
    """A filtered scan whose origin is the camera's vertical axis or, off_axis, KITTI-like
    (about 0.27 m behind the camera). Partial scans are centred within 30 deg of the camera's
    forward direction and, seen from the laser, cover the camera's own position: the renderer's
    arc rule ("nearest chord, else the edge arcs") presumes the camera inside the scan's span
    (see TestRenderOutsideTheSpan for what happens otherwise)."""
    full = draw(st.booleans())
    n = draw(st.integers(3, 1500))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    r = make_ranges(rng, n, draw(st.sampled_from(["smooth", "jagged", "steps"])))
    if off_axis:
        origin = np.array([draw(st.floats(-0.4, -0.2)), draw(st.floats(-0.08, 0.08)), draw(st.floats(-1.0, 1.0))])
    else:
        origin = np.array([0.0, 0.0, draw(st.floats(-1.0, 1.0))])
    if full:
        inc = 2 * np.pi / n
        a0 = draw(st.floats(-np.pi, np.pi))
    else:
        fov = np.radians(draw(st.floats(120.0 if off_axis else 60.0, 340.0)))
        centre = np.radians(draw(st.floats(-30.0, 30.0)))
        inc = fov / (n - 1)
        a0 = centre - fov / 2
    return LaserScan(float(a0), float(inc), r, origin, 0.8, full)


# --- the independent brute force ----------------------------------------------------------------


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _polyline(scan: LaserScan):
    r = np.asarray(scan.ranges_m, float)
    th = scan.angle_min_rad + scan.angle_increment_rad * np.arange(len(r))
    O = np.asarray(scan.origin_level, float)[:2]
    P = O + np.c_[r * np.cos(th), r * np.sin(th)]
    A, B = (P, np.roll(P, -1, axis=0)) if scan.full_circle else (P[:-1], P[1:])
    return r, th, O, A, B


def _beyond(scan: LaserScan, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(before the first beam, after the last) for bearings phi around the laser, the short way
    round from the span's middle: where a partial scan's edge arcs hold."""
    th0 = scan.angle_min_rad
    th1 = th0 + scan.angle_increment_rad * (len(scan.ranges_m) - 1)
    mid, half = 0.5 * (th0 + th1), 0.5 * (th1 - th0)
    rel = _wrap(phi - mid)
    return rel < -half, rel > half


def brute_force_depth(scan: LaserScan, rays_level: np.ndarray) -> np.ndarray:
    """(N,) nearest positive hit, float64, of each level-frame ray (N, 3), camera z = 1 (so the
    ray parameter is the depth), with the extruded scan: every chord P_k -> P_k+1, and for a
    partial scan the two edge arcs (circles of the edge ranges around the laser, at bearings
    beyond the span). Clipped like the renderer; no hit: MAX_D. (The chord intersection repeats
    reference_check.chord_cast_depth on purpose: this oracle is written apart from the code it checks.)"""
    r, th, O, A, B = _polyline(scan)
    E = B - A
    dx, dy = rays_level[:, 0:1], rays_level[:, 1:2]
    with np.errstate(divide="ignore", invalid="ignore"):
        den = dx * E[:, 1] - dy * E[:, 0]
        t = (A[:, 0] * E[:, 1] - A[:, 1] * E[:, 0]) / den
        s = (A[:, 0] * dy - A[:, 1] * dx) / den
    best = np.where((t > 0) & (s >= 0) & (s <= 1), t, np.inf).min(axis=1)
    if not scan.full_circle:
        px, py = rays_level[:, 0], rays_level[:, 1]
        dd, dO = px * px + py * py, px * O[0] + py * O[1]
        for r_edge, side in ((r[0], 0), (r[-1], 1)):
            disc = dO * dO - dd * (O @ O - r_edge * r_edge)
            for root in (-1.0, 1.0):
                with np.errstate(invalid="ignore"):
                    tt = (dO + root * np.sqrt(disc)) / dd
                beyond = _beyond(scan, np.arctan2(tt * py - O[1], tt * px - O[0]))[side]
                ok = (disc >= 0) & (tt > 0) & beyond & (tt < best)
                best = np.where(ok, tt, best)
    best[~np.isfinite(best)] = MAX_D
    return np.clip(best, MIN_D, MAX_D)


def distance_to_surface(scan: LaserScan, q: np.ndarray) -> np.ndarray:
    """(N,) horizontal distance of level-frame points q (N, 2) to the extruded scan's trace:
    the chords and, for a partial scan, the edge arcs."""
    r, th, O, A, B = _polyline(scan)
    E = B - A
    rel = q[:, None, :] - A[None]
    s = np.clip(np.sum(rel * E, axis=-1) / np.maximum(np.sum(E * E, axis=-1), 1e-300), 0, 1)
    dist = np.linalg.norm(rel - s[..., None] * E, axis=-1).min(axis=1)
    if not scan.full_circle:
        v = q - O
        before, after = _beyond(scan, np.arctan2(v[:, 1], v[:, 0]))
        rho = np.hypot(v[:, 0], v[:, 1])
        dist = np.where(before, np.minimum(dist, np.abs(rho - r[0])), dist)
        dist = np.where(after, np.minimum(dist, np.abs(rho - r[-1])), dist)
    return dist


def _turn(rays: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.c_[c * rays[:, 0] - s * rays[:, 1], s * rays[:, 0] + c * rays[:, 1], rays[:, 2]]


# Where the nearest-hit depth is ill-conditioned, a ray turned by a float32 rounding of its
# bearing (the renderer's on-axis path works in float32: up to ~4e-7 rad with 1500 beams) meets
# the surface at another depth: at chords met at grazing incidence (a jagged cloud seen edge-on:
# 0.01 deg incidence turns 1e-7 rad into ~1 cm at 20 m) and at the end points of occlusion
# steps. There no renderer can promise the depth to 1 mm; so each pixel's tolerance is 1 mm plus
# half the depth change of its ray turned by EPS_TURN (5x that rounding) either way, and the
# point it renders must lie on the surface within 1 mm.
EPS_TURN = 2e-6


def check_against_brute_force(scan: LaserScan, camera: PinholeCamera, R: np.ndarray) -> None:
    ref = render_reference_depth(scan, camera, R, MIN_D, MAX_D).astype(np.float64).ravel()
    rays = (camera.pixel_rays() @ R.T).reshape(-1, 3)
    exact = brute_force_depth(scan, rays)
    spread = np.maximum(
        np.abs(brute_force_depth(scan, _turn(rays, EPS_TURN)) - exact),
        np.abs(brute_force_depth(scan, _turn(rays, -EPS_TURN)) - exact),
    )
    err = np.abs(ref - exact) - (1e-3 + 0.5 * spread)
    worst = int(np.argmax(err))
    assert err[worst] <= 0, (
        f"pixel {np.unravel_index(worst, (camera.height, camera.width))}: render {ref[worst]:.6f} m, "
        f"brute force {exact[worst]:.6f} m, turned rays within {spread[worst]:.6f} m"
    )
    on = np.flatnonzero((ref > MIN_D) & (ref < MAX_D))
    assert distance_to_surface(scan, ref[on, None] * rays[on, :2]).max() <= 1e-3


# --- tests ------------------------------------------------------------------------------------


class TestBruteForce:
    """The checker itself, on answers known in closed form (else the property tests prove little)."""

    def test_circle_and_wall_known_answers(self):
        cam = PinholeCamera(20.0, 20.0, 19.5, 14.5, W, H)
        R = R_level_cam_from_gravity([0.0, 1.0, 0.0])
        rays = (cam.pixel_rays() @ R.T).reshape(-1, 3)
        # a wall 4 m ahead (x = 4), as a 3-beam partial scan at -45, 0, 45 deg
        wall = LaserScan(-np.pi / 4, np.pi / 4, np.array([4 * np.sqrt(2), 4.0, 4 * np.sqrt(2)]), np.zeros(3), 0.8)
        np.testing.assert_allclose(brute_force_depth(wall, rays), 4.0, atol=1e-12)
        # beyond a 20 deg span the edge arc of radius 3 holds: depth 3 / |ray_xy|
        arc = LaserScan(-np.radians(10), np.radians(20), np.array([3.0, 3.0]), np.zeros(3), 0.8)
        outside = np.abs(np.arctan2(rays[:, 1], rays[:, 0])) > np.radians(10)
        np.testing.assert_allclose(
            brute_force_depth(arc, rays)[outside], 3 / np.hypot(rays[outside, 0], rays[outside, 1])
        )

    def test_laser_behind_the_camera_known_answer(self):
        # a circle of radius 5 around a laser 0.27 m behind: hit where |t d - O| = 5
        O = np.array([-0.27, 0.0, 0.0])
        scan = LaserScan(-np.pi, 2 * np.pi / 20000, np.full(20000, 5.0), O, 1.73, True)
        d = np.array([[1.0, 0.3, 0.0]])
        t = brute_force_depth(scan, d)[0]
        assert np.linalg.norm(t * d[0, :2] - O[:2]) == pytest.approx(5.0, abs=1e-6)


def yaw_level(yaw_rad: float, g: np.ndarray, roll_rad: float) -> np.ndarray:
    """R_level_cam of a camera rolled about its optical axis, then tilted (gravity g), then turned
    to heading yaw_rad about the vertical (any heading: the view may straddle bearing +-pi)."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    cr, sr = np.cos(roll_rad), np.sin(roll_rad)
    roll = np.array([[cr, -sr, 0.0], [sr, cr, 0.0], [0.0, 0.0, 1.0]])
    return turn @ R_level_cam_from_gravity(g) @ roll


any_views = st.builds(
    yaw_level,
    st.floats(-np.pi, np.pi),
    st.builds(gravity_near_down, st.floats(0.0, 70.0), st.floats(0.0, 2 * np.pi)),
    st.floats(-np.pi, np.pi),
)
any_cameras = st.builds(
    lambda w, h, f, dcx, dcy: PinholeCamera(f, f, (w - 1) / 2 + dcx, (h - 1) / 2 + dcy, w, h),
    st.integers(1, 64),
    st.integers(1, 48),
    st.floats(4.0, 200.0),
    st.floats(-20.0, 20.0),
    st.floats(-20.0, 20.0),
)


def render_by_bearings(scan: LaserScan, camera: PinholeCamera, R: np.ndarray) -> np.ndarray:
    """The render with every bin filled and every pixel's bin taken from its own bearing (no view:
    neither the view's bins alone nor the row sweep)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(reference, "_view_bearings", lambda dx, dy: None)
        return render_reference_depth(scan, camera, R, MIN_D, MAX_D)


class TestOffAxisBinsByRows:
    @_settings(150)
    @given(scan=scans(off_axis=True), camera=any_cameras, R=any_views)
    def test_rows_and_bearings_give_the_same_depths(self, scan, camera, R):
        np.testing.assert_array_equal(
            render_reference_depth(scan, camera, R, MIN_D, MAX_D), render_by_bearings(scan, camera, R)
        )

    @pytest.mark.parametrize(
        "angle_min, R, cx",
        [
            (0.0, R_level_cam_from_gravity([0.0, 1.0, 0.0]), 200.0),  # forward: column 200 along bearing 0
            (-np.pi, np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]), 200.0),  # backward: bearing pi
            (-np.pi, np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]), 120.0),
        ],
        ids=["forward", "backward", "backward-off-centre"],
    )
    def test_a_column_of_rays_along_a_bin_edge_takes_the_bearings_side(self, angle_min, R, cx):
        # An axis-aligned camera whose cx is a whole number: a whole column of rays lies exactly on a
        # bin's edge (bearing 0, or pi), where a 360 deg scan given as a partial one (its first and
        # last beams at one bearing, 5.8 and 5.5 m apart) has its seam. Which side a ray takes is
        # rounding; the rows leave those pixels to their bearings, bit for bit.
        n = 1000
        r = 5.0 + 0.5 * np.cos(np.arange(n) * 2 * np.pi / (n - 1) * 3) + np.linspace(0.3, 0.0, n)
        scan = LaserScan(angle_min, 2 * np.pi / (n - 1), r, np.array([-0.27, 0.0, 0.08]), 1.73, False)
        cam = PinholeCamera(400.0, 400.0, cx, 100.0, 401, 201)
        reference._last_chords = None
        np.testing.assert_array_equal(
            render_reference_depth(scan, cam, R, MIN_D, MAX_D), render_by_bearings(scan, cam, R)
        )

    def test_the_rows_take_a_street_view_and_leave_a_view_straight_down(self):
        n = 1800
        r = 8.0 + 3.0 * np.sin(np.arange(n) * 0.05)
        scan = LaserScan(-np.pi, 2 * np.pi / n, r, np.array([-0.27, 0.0, 0.08]), 1.73, True)
        cam = PinholeCamera(721.5, 721.5, 609.6, 172.9, 1242, 375)  # KITTI's colour camera
        r_np = np.asarray(r)
        theta = scan.angle_min_rad + scan.angle_increment_rad * np.arange(n)
        P = scan.origin_level[:2] + np.c_[r_np * np.cos(theta), r_np * np.sin(theta)]
        level = R_level_cam_from_gravity([0.0, 1.0, 0.0])
        dx, dy = reference._level_rays_xy(cam, level)
        bearings = reference._view_bearings(dx, dy)
        assert np.degrees(bearings[1] - bearings[0]) == pytest.approx(81.5, abs=0.5)  # fx 721.5 over 1242 px
        in_view = reference._ChordBins.of_polyline(P, True, reference._view_turns(bearings))
        by_rows = in_view.nearest_hits_by_rows(cam, level, dx, dy, bearings).copy()
        assert in_view.per_bin.sum() < 0.4 * reference._ChordBins.of_polyline(P, True).per_bin.sum()
        np.testing.assert_array_equal(by_rows, reference._ChordBins.of_polyline(P, True).nearest_hits(dx, dy))
        down = R_level_cam_from_gravity([0.0, 0.0, 1.0])  # the optical axis along gravity: rays all around
        assert reference._view_bearings(*reference._level_rays_xy(cam, down)) is None
        np.testing.assert_array_equal(
            render_reference_depth(scan, cam, down, MIN_D, MAX_D), render_by_bearings(scan, cam, down)
        )


class TestRenderReferenceDepthProperties:
    @_settings(40)
    @given(scan=scans(off_axis=False), camera=small_cameras, g=poses)
    def test_on_axis_laser_matches_the_brute_force(self, scan, camera, g):
        check_against_brute_force(scan, camera, R_level_cam_from_gravity(g))

    @_settings(40)
    @given(scan=scans(off_axis=True), camera=small_cameras, g=poses)
    def test_off_axis_laser_matches_the_brute_force(self, scan, camera, g):
        check_against_brute_force(scan, camera, R_level_cam_from_gravity(g))

    @pytest.mark.parametrize("origin", [(0.0, 0.0, -0.6), (-0.27, -0.06, 0.07)], ids=["on-axis", "off-axis"])
    def test_edge_arcs_in_view(self, origin):
        # a 60 deg (on-axis) / 120 deg (off-axis) scan seen by a 90 deg camera turned 20 / 45 deg
        # to the left: a good part of the image lies beyond the span's left edge, on its arc
        fov = np.radians(60.0 if origin[0] == 0 else 120.0)
        n = 121
        r = 4.0 + np.sin(np.linspace(0, 6, n))
        scan = LaserScan(-fov / 2, fov / (n - 1), r, np.array(origin), 0.8)
        cam = PinholeCamera(20.0, 20.0, 19.5, 14.5, W, H)
        a = np.radians(20.0 if origin[0] == 0 else 45.0)
        g = np.array([0.0, 1.0, 0.0])
        R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]]) @ R_level_cam_from_gravity(g)
        rays = (cam.pixel_rays() @ R.T).reshape(-1, 3)
        O = np.asarray(origin)[:2]
        phi = np.arctan2(5 * rays[:, 1] - O[1], 5 * rays[:, 0] - O[0])  # bearing from the laser, 5 m out
        assert (phi > fov / 2).mean() > 0.2 and (phi < -fov / 2).sum() == 0
        check_against_brute_force(scan, cam, R)

    @_settings(25)
    @given(scan=scans(off_axis=False), g=poses, turn=st.integers(-2, 2))
    def test_invariant_under_whole_turns_of_a_full_circle(self, scan, g, turn):
        # a full-circle scan started at another beam (rolled), or its angles shifted by whole
        # turns, is the same surface
        if not scan.full_circle:
            scan = LaserScan(-np.pi, 2 * np.pi / len(scan.ranges_m), scan.ranges_m, scan.origin_level, 0.8, True)
        cam = PinholeCamera(30.0, 30.0, 19.5, 14.5, W, H)
        R = R_level_cam_from_gravity(g)
        ref = render_reference_depth(scan, cam, R, MIN_D, MAX_D)
        k = len(scan.ranges_m) // 3
        rolled = LaserScan(
            scan.angle_min_rad + k * scan.angle_increment_rad + 2 * np.pi * turn,
            scan.angle_increment_rad,
            np.roll(scan.ranges_m, -k),
            scan.origin_level,
            0.8,
            True,
        )
        other = render_reference_depth(rolled, cam, R, MIN_D, MAX_D)
        # the rolled wrap chord is an interior chord of the original and vice versa: the same
        # polyline, so only float32 rounding (ill-conditioned pixels aside) differs
        rays = (cam.pixel_rays() @ R.T).reshape(-1, 3)
        exact = brute_force_depth(scan, rays)
        spread = np.maximum(
            np.abs(brute_force_depth(scan, _turn(rays, EPS_TURN)) - exact),
            np.abs(brute_force_depth(scan, _turn(rays, -EPS_TURN)) - exact),
        )
        assert np.all(np.abs(ref - other).ravel() <= 1e-3 + spread)

    def test_smoke_shape_dtype_and_clipping(self):
        scan = LaserScan(-1.0, 0.01, np.full(201, 3.0), np.zeros(3), 0.8)
        cam = PinholeCamera(30.0, 30.0, 19.5, 14.5, W, H)
        R = R_level_cam_from_gravity([0.0, 1.0, 0.0])
        ref = render_reference_depth(scan, cam, R, 0.1, 10.0)
        assert ref.shape == (H, W) and ref.dtype == np.float32 and np.isfinite(ref).all()
        assert render_reference_depth(scan, cam, R, 0.1, 2.5).max() == np.float32(2.5)  # 3 m clipped
        assert render_reference_depth(scan, cam, R, 3.5, 10.0).min() == np.float32(3.5)

    @pytest.mark.parametrize("bad", [np.nan, 0.0, -1.0])
    def test_unfiltered_or_non_positive_ranges_raise(self, bad):
        r = np.full(11, 3.0)
        r[4] = bad
        cam = PinholeCamera(30.0, 30.0, 19.5, 14.5, W, H)
        for origin in (np.zeros(3), np.array([-0.27, 0.0, 0.0])):
            with pytest.raises(ValueError, match="NaN|positive"):
                render_reference_depth(LaserScan(-0.5, 0.1, r, origin, 0.8), cam, np.eye(3))


class TestRenderOutsideTheSpan:
    """Partial scans whose span does not hold the camera (seen from the laser), or whose angles
    are not given within [-pi, pi]: outside what the property tests above draw."""

    @pytest.mark.xfail(
        strict=True,
        reason=(
            "off-axis renderer: edge arcs are tried only for pixels that hit no chord, so where the camera "
            "lies outside a partial scan's span (seen from the laser) a ray that crosses an edge arc first "
            "and a chord later gets the chord's (farther) depth"
        ),
    )
    def test_nearest_hit_when_the_ray_crosses_an_edge_arc_before_a_chord(self):
        # Laser 0.3 m behind the camera; a two-beam scan at -24 deg (2.4 m) and -14 deg (0.5 m).
        # The camera is at bearing 0 from the laser: beyond the -14 deg edge, inside its 0.5 m
        # arc. The pixel's ray (bearing -28.8 deg from the camera) leaves that arc at bearing
        # -12 deg, t = 0.189, and only then crosses the chord, at t = 0.575.
        scan = LaserScan(np.radians(-24), np.radians(10), np.array([2.4, 0.5]), np.array([-0.3, 0.0, 0.0]), 1.7)
        cam = PinholeCamera(1.0, 1.0, -0.55, 0.0, 1, 1)  # one pixel, ray (0.55, 0, 1): right of forward
        R = R_level_cam_from_gravity([0.0, 1.0, 0.0])
        rays = (cam.pixel_rays() @ R.T).reshape(-1, 3)
        exact = brute_force_depth(scan, rays)[0]
        hit = exact * rays[0, :2] - scan.origin_level[:2]
        assert exact == pytest.approx(0.1891, abs=1e-4) and np.hypot(*hit) == pytest.approx(0.5)
        assert np.degrees(np.arctan2(hit[1], hit[0])) == pytest.approx(-12.0, abs=0.01)  # beyond -14 deg
        assert render_reference_depth(scan, cam, R, MIN_D, MAX_D)[0, 0] == pytest.approx(exact, abs=1e-3)  # 0.575

    def test_a_scan_from_0_to_340_deg_renders_as_its_off_axis_twin(self):
        # A 341-beam scan from 0 to 340 deg (a driver that counts 0 .. 2 pi). The camera's right
        # half (bearings -45 .. 0 = 315 .. 360 deg) lies in the scan (315 .. 340) or beyond its
        # 340 deg edge. The same scan with the laser 0.1 um off the axis takes the off-axis path,
        # which gets it right (it passes the brute force too).
        n = 341
        r = 3.0 + np.sin(np.radians(np.arange(n)))
        cam = PinholeCamera(20.0, 20.0, 19.5, 14.5, W, H)
        R = R_level_cam_from_gravity([0.0, 1.0, 0.0])
        rays = (cam.pixel_rays() @ R.T).reshape(-1, 3)
        twin = LaserScan(0.0, np.radians(1), r, np.array([-1e-7, 0.0, 0.0]), 0.8)
        off = render_reference_depth(twin, cam, R, MIN_D, MAX_D)
        np.testing.assert_allclose(off.ravel(), brute_force_depth(twin, rays), atol=1e-3)
        on = render_reference_depth(LaserScan(0.0, np.radians(1), r, np.zeros(3), 0.8), cam, R, MIN_D, MAX_D)
        np.testing.assert_allclose(on, off, atol=1e-3)  # (the right half was 0.5 m off before the bearings wrapped)


class TestRenderBackProjectRoundTrip:
    @_settings(30)
    @given(scan=st.one_of(scans(off_axis=False), scans(off_axis=True)), camera=small_cameras, g=poses)
    def test_rendered_points_lie_at_the_scan_range_along_their_bearing(self, scan, camera, g):
        R = R_level_cam_from_gravity(g)
        depth = render_reference_depth(scan, camera, R, MIN_D, MAX_D)
        keep = (depth > MIN_D) & (depth < MAX_D)
        p_level = camera.back_project(depth)[keep] @ R.T
        v = p_level[:, :2] - np.asarray(scan.origin_level)[:2]
        phi = np.arctan2(v[:, 1], v[:, 0])
        got = np.hypot(v[:, 0], v[:, 1])
        # the polyline's range along bearing phi from the laser: the chord of phi's beam pair
        r, th, O, A, B = _polyline(scan)
        n = len(r)
        f = _wrap(phi - scan.angle_min_rad) / scan.angle_increment_rad
        f = np.where(f < 0, f + 2 * np.pi / scan.angle_increment_rad, f)  # in beams past the first, [0, turn)
        if scan.full_circle:
            k = np.floor(f).astype(int) % n
        else:
            k = np.clip(np.floor(f).astype(int), 0, n - 2)
        a, b = A[k] - O, B[k] - O
        u = np.c_[np.cos(phi), np.sin(phi)]
        e = b - a
        want = (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]) / (u[:, 0] * e[:, 1] - u[:, 1] * e[:, 0])
        if not scan.full_circle:
            before, after = _beyond(scan, phi)
            want = np.where(before, r[0], np.where(after, r[-1], want))
        np.testing.assert_allclose(got, want, atol=1e-3, rtol=0)


# --- Gupta normals: world normals do not depend on the camera's orientation ------------------------

NCAM = PinholeCamera(60.0, 60.0, 39.5, 29.5, 80, 60)
ROOM = (  # planes n . x = c in a world frame (z up): floor, two walls, ceiling
    (np.array([0.0, 0.0, 1.0]), 0.0),
    (np.array([1.0, 0.0, 0.0]), 4.0),
    (np.array([0.0, 1.0, 0.0]), 2.5),
    (np.array([0.0, 0.0, 1.0]), 2.8),
)


def R_world_cam(yaw_deg: float, pitch_deg: float, roll_deg: float) -> np.ndarray:
    """Camera axes (x right, y down, z forward) in a world frame with z up: a level camera looking
    along world +x, then yawed (about world z), pitched (about its x) and rolled (about its z)."""
    level = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    y, p, r = np.radians([yaw_deg, pitch_deg, roll_deg])
    Rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    Rx = np.array([[1, 0, 0], [0, np.cos(p), -np.sin(p)], [0, np.sin(p), np.cos(p)]])
    Rr = np.array([[np.cos(r), -np.sin(r), 0], [np.sin(r), np.cos(r), 0], [0, 0, 1]])
    return Rz @ level @ Rx @ Rr


def room_depth(camera: PinholeCamera, R_wc: np.ndarray, position: np.ndarray, planes=ROOM):
    """(depth (H, W), index of the plane each pixel sees); 0 / -1 where no plane is hit."""
    rays_w = camera.pixel_rays() @ R_wc.T  # camera z = 1: the ray parameter is the depth
    best = np.full(rays_w.shape[:2], np.inf)
    which = np.full(rays_w.shape[:2], -1)
    for i, (n, c) in enumerate(planes):
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            t = (c - n @ position) / (rays_w @ n)
        hit = (t > 0) & (t < best)
        best = np.where(hit, t, best)
        which = np.where(hit, i, which)
    return np.where(np.isfinite(best), best, 0.0), which


def pure_windows(which: np.ndarray, radius: int) -> np.ndarray:
    """Pixels whose whole (2r+1)^2 window sees one plane (inside the image)."""
    H_, W_ = which.shape
    pure = np.zeros_like(which, bool)
    for v in range(radius, H_ - radius):
        for u in range(radius, W_ - radius):
            win = which[v - radius : v + radius + 1, u - radius : u + radius + 1]
            pure[v, u] = which[v, u] >= 0 and (win == which[v, u]).all()
    return pure


orientations = st.tuples(st.floats(-180.0, 180.0), st.floats(-35.0, 35.0), st.floats(-30.0, 30.0))


class TestGuptaNormalsUnderRotation:
    def test_smoke_and_shape(self):
        depth, _ = room_depth(NCAM, R_world_cam(20, -20, 5), np.array([1.0, 0.5, 1.4]))
        N = gupta_normals(depth, None, NCAM, radius=3)
        assert N.shape == (60, 80, 3)
        ok = np.isfinite(N).all(axis=-1)
        np.testing.assert_allclose(np.linalg.norm(N[ok], axis=-1), 1.0, atol=1e-12)

    def test_bad_input_raises(self):
        with pytest.raises(ValueError, match="depth_m must be"):
            gupta_normals(np.ones((10, 10)), None, NCAM)
        with pytest.raises(ValueError, match="radius"):
            gupta_normals(np.ones((60, 80)), None, NCAM, radius=0)

    @_settings(15)
    @given(orient=orientations, radius=st.sampled_from([2, 3, 5]))
    def test_world_normals_do_not_depend_on_the_camera_orientation(self, orient, radius):
        position = np.array([1.0, 0.5, 1.4])
        R = R_world_cam(*orient)
        depth, which = room_depth(NCAM, R, position)
        pure = pure_windows(which, radius)
        if pure.sum() < 50:
            return  # looking into a corner at this radius: too little of one plane
        N = gupta_normals(depth, None, NCAM, radius=radius)
        world = N[pure] @ R.T  # n_world = R_world_cam n_cam
        # expected: each plane's normal, oriented away from the camera (n . (x - position) > 0)
        n = np.stack([ROOM[i][0] for i in which[pure]])
        c = np.array([ROOM[i][1] for i in which[pure]])
        n = n * np.sign(c - n @ position)[:, None]
        np.testing.assert_allclose(world, n, atol=1e-7)

    @_settings(15)
    @given(first=orientations, turn=st.tuples(st.floats(-25.0, 25.0), st.floats(-25.0, 25.0), st.floats(-25.0, 25.0)))
    def test_one_plane_turns_with_the_camera(self, first, turn):
        # one world plane n . x = 2 (camera centre at the origin), in front of a first camera
        # and of a second one turned by up to 25 deg about each axis about the same centre: each
        # camera's normals, turned into the world, are n at every pixel (the border windows are
        # partial: still exact for a plane)
        R1 = R_world_cam(*first)
        R2 = R1 @ R_world_cam(*turn) @ R_world_cam(0.0, 0.0, 0.0).T
        n = R1 @ (np.array([0.3, -0.4, 1.0]) / np.linalg.norm([0.3, -0.4, 1.0]))
        for R in (R1, R2):
            denom = NCAM.pixel_rays() @ (R.T @ n)
            assert denom.min() > 0.05  # the plane fills the image
            N = gupta_normals(2.0 / denom, None, NCAM, radius=3)
            np.testing.assert_allclose(
                N.reshape(-1, 3) @ R.T, np.broadcast_to(n, (NCAM.height * NCAM.width, 3)), atol=1e-7
            )


# --- gravity under a horizontal flip ------------------------------------------------------------

GCAM = PinholeCamera(120.0, 120.0, 74.0, 55.0, 160, 120)  # cx off centre: the flip must move it


def flipped_camera(camera: PinholeCamera) -> PinholeCamera:
    return PinholeCamera(camera.fx, camera.fy, camera.width - 1 - camera.cx, camera.cy, camera.width, camera.height)


FLOOR_AND_TWO_WALLS = ROOM[:3]
room_views = st.tuples(st.floats(-30.0, 30.0), st.floats(-30.0, -5.0), st.floats(-15.0, 15.0))


class TestGravityUnderAHorizontalFlip:
    @_settings(12)
    @given(view=room_views, hole_seed=st.integers(0, 2**31 - 1))
    def test_flip_negates_the_x_component(self, view, hole_seed):
        yaw, pitch, roll = view
        R = R_world_cam(yaw, pitch, roll)
        g_true = R.T @ np.array([0.0, 0.0, -1.0])
        depth, _ = room_depth(GCAM, R, np.array([1.0, 0.5, 1.4]), FLOOR_AND_TWO_WALLS)
        rng = np.random.default_rng(hole_seed)
        missing = rng.random(depth.shape) < 0.05  # sensor holes, flipped with the depth
        missing[: rng.integers(0, 20), : rng.integers(0, 60)] = True  # and an asymmetric block

        N = gupta_normals(depth, missing, GCAM, radius=10)
        Nf = gupta_normals(depth[:, ::-1], missing[:, ::-1], flipped_camera(GCAM), radius=10)
        # Every normal mirrors, NaN where NaN: the flip moves the large missing block from the
        # left of the image to the right, where running box sums leave round-off in windows
        # without any valid pixel (normals.py's direct integer moments make those NaN on both sides)
        mirror = np.array([-1.0, 1.0, 1.0])
        ok = np.isfinite(N).all(axis=-1)
        assert ok.sum() > 0.5 * ok.size
        np.testing.assert_array_equal(np.isfinite(Nf).all(axis=-1), ok[:, ::-1])
        np.testing.assert_allclose(Nf[:, ::-1][ok], N[ok] * mirror, atol=1e-8)

        g = gupta_gravity(N)
        gf = gupta_gravity(Nf)
        assert angle_between_deg(g, g_true) < 0.5  # the known answer (corner windows bias it)
        assert angle_between_deg(gf, g * mirror) < 1e-3

        est, est_f = estimate_gravity(N), estimate_gravity(Nf)
        assert est.rule == est_f.rule and est.flags == est_f.flags
        assert angle_between_deg(est_f.gravity_cam, est.gravity_cam * mirror) < 1e-3
        assert est.tilt_deg == pytest.approx(est_f.tilt_deg, abs=1e-3)

    def test_the_flip_is_no_symmetry_of_the_scene(self):
        # the rolled view's gravity has a clear x component, so the negation is really tested
        R = R_world_cam(20.0, -20.0, 12.0)
        depth, _ = room_depth(GCAM, R, np.array([1.0, 0.5, 1.4]), FLOOR_AND_TWO_WALLS)
        g = gupta_gravity(gupta_normals(depth, None, GCAM, radius=10))
        assert abs(g[0]) > 0.15

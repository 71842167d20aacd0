"""laserline.geometry.registration on small synthetic cameras (the NYU Kinect's own parameters
are tested in tests/sources/nyu_raw/)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from laserline.geometry.camera import PinholeCamera
from laserline.geometry.registration import (
    disparity_to_depth,
    register_depth,
    undistort_image,
    undistorted_rays,
)

# the NYU toolbox's constants (camera_params.m), written out so that this file stands alone
P1, P2, MIN_VALID, INVALID, MAX_D = 351.3, 1092.5, 600, 2047, 10.0

DEPTH_CAM = PinholeCamera(100.0, 101.0, 81.3, 58.6, 160, 120)  # wider and denser than the colour camera
RGB_CAM = PinholeCamera(70.0, 69.0, 38.2, 30.9, 80, 60)
NO_DISTORTION = np.zeros(5)
DISTORTION = np.array([-0.1, 0.39, 0.0019, -0.0019, -0.51])  # about the Kinect depth camera's
# a lens camera with the Kinect depth camera's field of view (x up to 0.55): further out that
# distortion stops being invertible by the fixed-point iteration (as in OpenCV)
LENS_CAM = PinholeCamera(146.0, 146.5, 78.3, 59.6, 160, 120)


def rot(axis, deg):
    a = np.radians(deg)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]], float)
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K


class TestDisparityToDepth:
    def test_known_values(self):
        raw = np.array([600, 700, 1000, 1090])
        want = [P1 / (P2 - 600), P1 / (P2 - 700), P1 / (P2 - 1000), MAX_D]  # 0.713, 0.895, 3.798, 140.5 clipped
        np.testing.assert_allclose(disparity_to_depth(raw, P1, P2, MIN_VALID, INVALID, MAX_D), want, rtol=1e-6)

    def test_invalid_codes_are_zero(self):
        raw = np.array([0, 599, 1092.5, 1500, 2046, 2047, 4095])  # under min, at/after the pole, no reading
        np.testing.assert_array_equal(disparity_to_depth(raw, P1, P2, MIN_VALID, INVALID, MAX_D), 0.0)

    def test_shape_dtype_and_order(self):
        raw = np.random.default_rng(0).integers(0, 2048, (48, 64)).astype(np.uint16)
        d = disparity_to_depth(raw, P1, P2, MIN_VALID, INVALID, MAX_D)
        assert d.shape == (48, 64) and d.dtype == np.float32
        assert d.min() >= 0 and d.max() <= MAX_D
        # depth grows with disparity code over the valid codes
        codes = np.arange(MIN_VALID, 1092)
        dc = disparity_to_depth(codes, P1, P2, MIN_VALID, INVALID, MAX_D)
        assert np.all(np.diff(dc) >= 0) and dc[0] > 0


def plane_depth(camera, rays, n, c):
    """Camera-z depth of the plane n . p = c along rays (H, W, 3) with z = 1."""
    return c / (rays @ n)


class TestRegisterDepth:
    R = rot(np.array([0.3, 1.0, -0.2]) / np.linalg.norm([0.3, 1.0, -0.2]), 2.0)
    t = np.array([0.05, -0.01, 0.02])

    def test_identity_extrinsics_give_the_depth_back(self):
        depth = np.random.default_rng(1).uniform(0.5, 8.0, (120, 160))
        depth[10:20, 5:9] = 0.0  # missing stays missing
        reg = register_depth(depth, DEPTH_CAM, NO_DISTORTION, np.eye(3), np.zeros(3), DEPTH_CAM)
        assert reg.dtype == np.float32 and reg.shape == (120, 160)
        np.testing.assert_array_equal(reg, depth.astype(np.float32))

    @settings(max_examples=15, deadline=None, derandomize=True, database=None)
    @given(nx=st.floats(-0.5, 0.5), ny=st.floats(-0.5, 0.5), c=st.floats(0.8, 6.0))
    def test_plane_against_the_analytic_colour_depth(self, nx, ny, c):
        n = np.array([nx, ny, 1.0])
        n /= np.linalg.norm(n)
        depth = plane_depth(DEPTH_CAM, DEPTH_CAM.pixel_rays(), n, c)
        reg = register_depth(depth, DEPTH_CAM, NO_DISTORTION, self.R, self.t, RGB_CAM)
        assert reg.shape == (RGB_CAM.height, RGB_CAM.width)
        # the plane in the colour frame: (R n) . q = c + (R n) . t
        n_c = self.R @ n
        c_c = c + n_c @ self.t
        # each registered value is the colour z of a point that rounds to the pixel: the plane's
        # depth somewhere in the pixel's square, i.e. between its values at the square's corners
        # (1 / z is linear in (u, v) on a plane)
        corners = []
        for du in (-0.5, 0.5):
            for dv in (-0.5, 0.5):
                cam = PinholeCamera(
                    RGB_CAM.fx, RGB_CAM.fy, RGB_CAM.cx - du, RGB_CAM.cy - dv, RGB_CAM.width, RGB_CAM.height
                )
                corners.append(plane_depth(cam, cam.pixel_rays(), n_c, c_c))
        lo, hi = np.min(corners, axis=0), np.max(corners, axis=0)
        ok = reg > 0
        interior = np.zeros_like(ok)
        interior[5:-5, 5:-5] = True
        assert ok[interior].mean() > 0.99  # the denser depth camera leaves no holes inside
        assert np.all(reg[ok] >= lo[ok] * (1 - 1e-6)) and np.all(reg[ok] <= hi[ok] * (1 + 1e-6))
        centre = plane_depth(RGB_CAM, RGB_CAM.pixel_rays(), n_c, c_c)
        assert np.abs(reg[ok] - centre[ok]).max() > 0  # not the pixel centres' depth: the rounding shows

    def test_the_nearest_point_wins(self):
        # a box 1 m away in front of a wall at 3 m, the cameras 10 cm apart: where both land on a
        # colour pixel the box wins; registering the union = the pixelwise nearest of the parts
        depth = np.full((120, 160), 3.0)
        box = np.zeros((120, 160), bool)
        box[40:80, 60:100] = True
        depth[box] = 1.0
        t = np.array([0.1, 0.0, 0.0])
        both = register_depth(depth, DEPTH_CAM, NO_DISTORTION, np.eye(3), t, RGB_CAM)
        near = register_depth(np.where(box, depth, 0.0), DEPTH_CAM, NO_DISTORTION, np.eye(3), t, RGB_CAM)
        far = register_depth(np.where(box, 0.0, depth), DEPTH_CAM, NO_DISTORTION, np.eye(3), t, RGB_CAM)
        inf = np.float32(np.inf)
        want = np.minimum(np.where(near > 0, near, inf), np.where(far > 0, far, inf))
        np.testing.assert_array_equal(both, np.where(np.isfinite(want), want, 0))
        overlap = (near > 0) & (far > 0)
        assert overlap.sum() > 20 and np.all(both[overlap] == near[overlap])

    def test_points_behind_the_colour_camera_are_dropped(self):
        depth = np.full((120, 160), 0.5)
        reg = register_depth(depth, DEPTH_CAM, NO_DISTORTION, np.eye(3), np.array([0, 0, -1.0]), RGB_CAM)
        assert not reg.any()

    def test_wrong_shape_raises(self):
        with pytest.raises(ValueError, match="not the depth camera's 120x160"):
            register_depth(np.ones((60, 80)), DEPTH_CAM, NO_DISTORTION, np.eye(3), np.zeros(3), RGB_CAM)


def distort_points(xy: np.ndarray, camera, distortion) -> np.ndarray:
    """The lens's forward model (OpenCV's projectPoints): normalised (N, 2) -> distorted pixels (N, 2)."""
    uv, _ = cv2.projectPoints(np.c_[xy, np.ones(len(xy))], np.zeros(3), np.zeros(3), camera.K, np.asarray(distortion))
    return uv.reshape(-1, 2)


class TestDistortionModel:
    def test_undistorted_rays_invert_the_lens(self):
        rays = undistorted_rays(LENS_CAM, DISTORTION)
        assert rays.shape == (120, 160, 3) and np.all(rays[..., 2] == 1.0)
        u, v = np.meshgrid(np.arange(160.0), np.arange(120.0))
        back = distort_points(rays[..., :2].reshape(-1, 2), LENS_CAM, DISTORTION)
        np.testing.assert_allclose(back, np.c_[u.ravel(), v.ravel()], atol=1e-6)
        cv = cv2.undistortPoints(
            np.c_[u.ravel(), v.ravel()][:, None],
            LENS_CAM.K,
            DISTORTION,
            criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12),
        )
        np.testing.assert_allclose(rays[..., :2].reshape(-1, 2), cv.reshape(-1, 2), atol=1e-6)

    def test_no_distortion_rays_are_the_pinhole_rays(self):
        np.testing.assert_allclose(undistorted_rays(RGB_CAM, NO_DISTORTION), RGB_CAM.pixel_rays(), atol=1e-15)


class TestUndistortImage:
    @pytest.mark.parametrize("interpolation", [cv2.INTER_LINEAR, cv2.INTER_NEAREST])
    def test_zero_distortion_is_the_identity(self, interpolation):
        rng = np.random.default_rng(3)
        colour = rng.integers(0, 256, (60, 80, 3), dtype=np.uint8)
        depth = rng.uniform(0.5, 8.0, (60, 80)).astype(np.float32)
        np.testing.assert_array_equal(undistort_image(colour, RGB_CAM, NO_DISTORTION, interpolation), colour)
        np.testing.assert_array_equal(undistort_image(depth, RGB_CAM, NO_DISTORTION, interpolation), depth)

    def test_distortion_known_answer_on_a_ramp(self):
        # the undistorted pixel (u, v) shows the distorted image at distort(ray(u, v)); on a
        # linear ramp bilinear sampling is exact up to OpenCV's 1/32 px interpolation grid
        u, v = np.meshgrid(np.arange(160.0), np.arange(120.0))
        ramp = (2 * u + 3 * v).astype(np.float32)
        out = undistort_image(ramp, LENS_CAM, DISTORTION)
        src = distort_points(LENS_CAM.pixel_rays()[..., :2].reshape(-1, 2), LENS_CAM, DISTORTION).reshape(120, 160, 2)
        inside = (src[..., 0] >= 0) & (src[..., 0] <= 159) & (src[..., 1] >= 0) & (src[..., 1] <= 119)
        assert inside.mean() > 0.8
        np.testing.assert_allclose(out[inside], (2 * src[..., 0] + 3 * src[..., 1])[inside], atol=5 / 32 * 1.01)
        assert np.abs(out - ramp)[inside].max() > 1  # the distortion does move pixels


def _reference_supersampled(depth, dcam, dist, T, cam):
    """The supersampled registration as it was first written (float64 register_depth on the
    np.repeat / cv2.resize sub-pixel map): what register_depth_supersampled must still answer."""
    import math

    from laserline.geometry.camera import Size

    s = int(min(4, max(1, math.ceil(max(cam.fx / dcam.fx, cam.fy / dcam.fy) - 1e-6))))
    if s > 1:
        size = (dcam.width * s, dcam.height * s)
        d = np.asarray(depth, np.float32)
        nearest = np.repeat(np.repeat(d, s, axis=0), s, axis=1)
        with np.errstate(divide="ignore"):
            inverse = np.where(d > 0, 1.0 / d, 0).astype(np.float32)
            linear_inverse = cv2.resize(inverse, size, interpolation=cv2.INTER_LINEAR)
            linear = np.where(linear_inverse > 0, 1.0 / linear_inverse, 0).astype(np.float32)
        full = cv2.resize((d > 0).astype(np.float32), size, interpolation=cv2.INTER_LINEAR) > 1 - 1e-6
        depth = np.where(full & (np.abs(linear - nearest) <= 0.02 * nearest), linear, nearest)
        dcam = dcam.resize(Size(*size))
    return register_depth(depth, dcam, dist, T[:3, :3], T[:3, 3], cam)


class TestRegisterDepthSupersampled:
    """The fast registration (float32, row blocks) answers as the float64 one: on a room-like
    scene (a slanted floor, a box in front of a wall, holes), for s = 1, 2, 3 (colour focal
    lengths 0.8, 1.6 and 2.6 times the depth camera's), with and without lens distortion."""

    @staticmethod
    def scene(cam, dist):
        rays = undistorted_rays(cam, dist)
        wall = plane_depth(cam, rays, np.array([0.1, -0.05, 1.0]), 3.0)
        box = plane_depth(cam, rays, np.array([0.0, 0.0, 1.0]), 1.4)
        floor = plane_depth(cam, rays, np.array([0.0, 1.0, -0.2]), 0.9)
        d = np.where((rays[..., 0] > -0.12) & (rays[..., 0] < 0.08) & (rays[..., 1] < 0.05), box, wall)
        d = np.where((floor > 0) & (floor < d), floor, d)
        rng = np.random.default_rng(5)
        d[rng.random(d.shape) < 0.03] = 0  # holes
        d[40:44, 20:60] = 0
        return d.astype(np.float32)

    @pytest.mark.parametrize("scale,s", [(0.8, 1), (1.6, 2), (2.6, 3)])
    @pytest.mark.parametrize("lens", [False, True])
    def test_same_answers_as_the_float64_registration(self, scale, s, lens):
        from laserline.geometry.registration import register_depth_supersampled, supersample_factor

        dcam, dist = (LENS_CAM, DISTORTION) if lens else (DEPTH_CAM, NO_DISTORTION)
        cam = PinholeCamera(dcam.fx * scale, dcam.fy * scale, 39.7, 30.2, 80, 60)
        assert supersample_factor(dcam, cam) == s
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = rot([0.2, 1.0, 0.1], 3.0), [0.025, -0.004, 0.01]
        depth = self.scene(dcam, dist)
        want = _reference_supersampled(depth, dcam, dist, T, cam)
        got = register_depth_supersampled(depth, dcam, dist, T, cam)
        assert got.dtype == np.float32 and got.shape == want.shape
        assert (want > 0).mean() > 0.6
        same_mask = (got > 0) == (want > 0)
        both = (got > 0) & (want > 0)
        close = np.abs(got[both] - want[both]) <= 1e-6 * want[both]
        assert same_mask.mean() > 0.999 and close.mean() > 0.999, (same_mask.mean(), close.mean())

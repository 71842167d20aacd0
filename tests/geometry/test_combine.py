"""geometry.combine: several lasers' references in one, by height band, on analytic scenes."""

from __future__ import annotations

import numpy as np
import pytest

from laserline.geometry.camera import NYU_COLOR_CAMERA, Size
from laserline.geometry.combine import band_edges_z, combine_reference_depths, combined_reference, filtered_scans
from laserline.geometry.gravity import R_level_cam_from_gravity, ray_rise
from laserline.geometry.reference import ReferenceSpec, render_reference_depth
from laserline.geometry.scan import LaserScan, NoReturnsError, filter_scan

from .helpers import rotation

CAMERA_HEIGHT_M = 1.2
BOX_X_M = (1.5, 2.0)  # a low box (a step across the room) in front of the camera ...
BOX_TOP_M = 0.4  # ... 0.4 m high above the floor
WALL_X_M = 3.0  # and the wall behind it
SPEC = ReferenceSpec()


def plane_scan(
    x_m: float, height_m: float, origin_xy=(0.0, 0.0), fov_deg: float = 170.0, step_deg: float = 0.25
) -> LaserScan:
    """The exact scan of the vertical plane x = x_m (level frame) by a laser at ``height_m``
    above the floor, ``origin_xy`` its position in the level frame."""
    n = int(round(fov_deg / step_deg)) + 1
    a0, inc = -np.radians(fov_deg) / 2, np.radians(step_deg)
    theta = a0 + inc * np.arange(n)
    ranges = (x_m - origin_xy[0]) / np.cos(theta)
    origin = np.array([origin_xy[0], origin_xy[1], height_m - CAMERA_HEIGHT_M])
    return LaserScan(a0, inc, ranges, origin, height_m)


def scene(size: Size | None = None, pitch_deg: float = -30.0, roll_deg: float = 4.0):
    """(camera, R_level_cam, truth depth (H, W)) of the step scene: floor, box, wall."""
    cam = NYU_COLOR_CAMERA if size is None else NYU_COLOR_CAMERA.resize(size)
    g = rotation(pitch_deg, roll_deg).T @ np.array([0.0, 0.0, -1.0])
    R = R_level_cam_from_gravity(g)
    rays = cam.pixel_rays() @ R.T  # level-frame ray per unit depth (camera at height CAMERA_HEIGHT_M)
    x, z = rays[..., 0], rays[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        cands = [np.where(z < 0, -CAMERA_HEIGHT_M / z, np.inf), np.where(x > 0, WALL_X_M / x, np.inf)]
        t = BOX_X_M[0] / x  # the box's front face
        cands.append(np.where((x > 0) & (CAMERA_HEIGHT_M + t * z <= BOX_TOP_M), t, np.inf))
        t = (BOX_TOP_M - CAMERA_HEIGHT_M) / z  # its top
        cands.append(np.where((z < 0) & (t * x >= BOX_X_M[0]) & (t * x <= BOX_X_M[1]), t, np.inf))
    return cam, R, np.min(cands, axis=0)


def lasers():
    """The 0.2 m laser sees the box's face, the 0.8 m laser the wall over it."""
    return [filter_scan(plane_scan(BOX_X_M[0], 0.2)), filter_scan(plane_scan(WALL_X_M, 0.8))]


class TestBandEdges:
    def test_halfway_between_planes_in_the_input_order(self):
        lo, hi = band_edges_z([0.4, -1.0, -0.2])
        assert np.allclose(lo, [0.1, -np.inf, -0.6]) and np.allclose(hi, [np.inf, -0.6, 0.1])

    def test_one_plane_owns_every_height(self):
        assert band_edges_z([0.3]) == (np.array([-np.inf]), np.array([np.inf]))

    @pytest.mark.parametrize("planes", [[0.2, 0.2], [0.2, 0.2005], [np.nan], []])
    def test_coinciding_or_missing_planes_are_refused(self, planes):
        with pytest.raises(ValueError, match="plane"):
            band_edges_z(planes)


class TestCombineReferenceDepths:
    def test_shapes_and_nan_are_checked(self):
        with pytest.raises(ValueError, match=r"\(K, H, W\)"):
            combine_reference_depths(np.ones((2, 3)), [0.0, 1.0], np.zeros((2, 3)))
        with pytest.raises(ValueError, match="2 depth maps but 1"):
            combine_reference_depths(np.ones((2, 2, 3)), [0.0], np.zeros((2, 3)))
        with pytest.raises(ValueError, match="NaN"):
            combine_reference_depths(np.full((1, 2, 3), np.nan), [0.0], np.zeros((2, 3)))

    def test_a_known_answer_per_case(self):
        # planes at level z -1 and 0 (bands below / above -0.5); one pixel per case, rise u per metre
        t = np.array([[[2.0, 2.0, 2.0, 0.5]], [[5.0, 1.0, 5.0, 5.0]]])
        u = np.array([[-0.5, -0.5, 0.0, 0.5]])
        # looking down at 0.5 m per metre: above -0.5 for t < 1; the lower surface at 2 (in its band)
        # beats the upper at 5 (out of its band); with the upper at 1 the ray leaves before it
        # crosses down; horizontal in the upper band: the upper surface; looking up: the upper.
        assert np.allclose(combine_reference_depths(t, [-1.0, 0.0], u), [[2.0, 1.0, 5.0, 5.0]])
        # the step: the lower surface at 0.5 is passed while still above -0.5: the ray leaves on
        # the halfway height, at t = 1, before the upper surface at 5
        assert np.allclose(combine_reference_depths(np.array([[[0.5]], [[5.0]]]), [-1.0, 0.0], np.array([[-0.5]])), 1.0)


class TestOneLaser:
    @pytest.mark.parametrize("origin_xy", [(0.0, 0.0), (-0.27, 0.05)])  # on the camera's axis; KITTI-like, off it
    def test_equals_its_own_reference_bit_for_bit(self, origin_xy):
        cam, R, _ = scene(Size(160, 120))
        raw = plane_scan(WALL_X_M, 0.8, origin_xy)
        sizes = (Size(64, 48), Size(40, 30))
        combined = combined_reference(SPEC, filtered_scans(SPEC, [raw]), cam, R, sizes)  # filtered as make filters
        single = SPEC.make(raw, cam, R, sizes)
        assert combined.full.dtype == np.float32
        assert np.array_equal(combined.full, SPEC.render(single.scan_filtered, cam, R))
        assert np.array_equal(combined.full, single.full)
        for s in sizes:
            assert np.array_equal(combined.resized[s], single.resized[s])

    def test_no_scan_is_refused(self):
        cam, R, _ = scene(Size(16, 12))
        with pytest.raises(ValueError, match="at least one"):
            combined_reference(SPEC, [], cam, R)

    def test_scans_without_a_return_are_left_out(self):
        empty = plane_scan(WALL_X_M, 1.4)
        empty = LaserScan(
            empty.angle_min_rad,
            empty.angle_increment_rad,
            np.full(len(empty.ranges_m), np.nan),
            empty.origin_level,
            empty.height_m,
        )
        kept = filtered_scans(SPEC, [plane_scan(WALL_X_M, 0.8), empty])
        assert len(kept) == 1 and kept[0].height_m == 0.8
        with pytest.raises(NoReturnsError, match="none of the 1"):
            filtered_scans(SPEC, [empty])


class TestStepScene:
    """A 0.4 m box 1.5 m away and a wall at 3 m: the 0.2 m laser sees the box, the 0.8 m laser the wall."""

    @pytest.mark.parametrize("size", [None, Size(64, 48)])  # the rule is one of geometry: the same at any size
    def test_each_band_comes_from_its_laser(self, size):
        cam, R, _ = scene(size)
        low, high = lasers()
        combined = combined_reference(SPEC, [low, high], cam, R).full.astype(np.float64)
        singles = [
            render_reference_depth(s, cam, R, SPEC.min_depth_m, SPEC.max_depth_m).astype(np.float64)
            for s in (low, high)
        ]
        p = cam.pixel_rays() @ R.T * combined[..., None]
        x, h = p[..., 0], p[..., 2] + CAMERA_HEIGHT_M  # the combined surface's point: ahead, above the floor
        below, above = h < 0.5 - 1e-5, h > 0.5 + 1e-5
        step = ~below & ~above
        assert np.array_equal(combined[below], singles[0][below]) and np.allclose(x[below], BOX_X_M[0], atol=1e-4)
        assert np.array_equal(combined[above], singles[1][above]) and np.allclose(x[above], WALL_X_M, atol=1e-4)
        # the halfway height joins them: between the box's face and the wall
        assert np.all((x[step] >= BOX_X_M[0] - 1e-4) & (x[step] <= WALL_X_M + 1e-4))
        assert below.mean() > 0.2 and above.mean() > 0.1 and step.mean() > 0.05  # every case is in view

    def test_it_is_the_first_exit_from_the_bands_free_space(self):
        """A brute-force march along each ray (1 mm steps) through the free space the two scans
        describe, in the scene's own terms: below 0.5 m free before x = 1.5, above before x = 3."""
        cam, R, _ = scene(Size(40, 30))
        combined = combined_reference(ReferenceSpec(max_depth_m=50.0), lasers(), cam, R).full
        rays = cam.pixel_rays() @ R.T
        t = np.arange(1, 12_000) * 1e-3
        p = rays[..., None, :] * t[:, None]  # (H, W, T, 3)
        h = p[..., 2] + CAMERA_HEIGHT_M
        free = np.where(h < 0.5, p[..., 0] < BOX_X_M[0], p[..., 0] < WALL_X_M)
        first = t[np.argmin(free, axis=-1)]  # the first step outside
        assert np.abs(combined - first).max() <= 1.01e-3

    def test_it_beats_each_single_laser_in_the_other_lasers_band(self):
        cam, R, truth = scene(Size(160, 120))
        low, high = lasers()
        combined = combined_reference(SPEC, [low, high], cam, R).full
        h = (cam.pixel_rays() @ R.T)[..., 2] * truth + CAMERA_HEIGHT_M  # the true point above the floor

        def rms(ref, band):
            return float(np.sqrt(np.mean((ref[band] - truth[band]) ** 2)))

        singles = [SPEC.render(s, cam, R) for s in (low, high)]
        lower, upper = h < 0.5, h >= 0.5
        assert rms(combined, lower) < 0.5 * rms(singles[1], lower)  # the 0.8 m laser alone sees past the box
        assert rms(combined, upper) < 0.5 * rms(singles[0], upper)  # the 0.2 m laser alone misses the wall over it
        assert (
            rms(combined, lower) <= rms(singles[0], lower) + 1e-6
            and rms(combined, upper) <= rms(singles[1], upper) + 1e-6
        )

    def test_per_ray_a_crop_is_the_same_surface(self):
        cam, R, _ = scene(Size(160, 120))
        full = combined_reference(SPEC, lasers(), cam, R).full
        crop = combined_reference(SPEC, lasers(), cam.crop(30, 20, 50, 60), R).full
        assert np.allclose(crop, full[20:80, 30:80], atol=1e-5)

    def test_rise_is_the_level_height_per_metre_of_depth(self):
        cam, R, _ = scene(Size(16, 12), pitch_deg=0.0, roll_deg=0.0)  # level: image rows go down by y = (v - cy) / fy
        _, y = cam.normalized_coordinates()
        assert np.allclose(ray_rise(cam, R), -np.repeat(y[:, None], 16, axis=1))

"""geometry.laser_pixels: the pixels a scan's returns cross."""

import numpy as np
import pytest

from laserline.geometry.camera import PinholeCamera
from laserline.geometry.gravity import R_level_cam_from_gravity
from laserline.geometry.laser_pixels import scan_pixel_mask
from laserline.geometry.scan import LaserScan

CAM = PinholeCamera(50.0, 50.0, 39.5, 24.0, 80, 60)
UPRIGHT = R_level_cam_from_gravity(np.array([0.0, 1.0, 0.0]))


def wall_scan(distance_m: float, origin_z_m: float, beams: int = 121) -> LaserScan:
    """A wall at x = distance, seen by a laser on the camera's vertical axis over +-60 deg."""
    a = np.radians(np.linspace(-60, 60, beams))
    return LaserScan(float(a[0]), float(a[1] - a[0]), distance_m / np.cos(a), np.array([0.0, 0.0, origin_z_m]), 1.0)


class TestScanPixelMask:
    def test_plane_at_the_camera_is_the_principal_row(self):
        m = scan_pixel_mask(wall_scan(3.0, 0.0), CAM, UPRIGHT)
        # the plane through the camera centre projects onto row cy = 24; the wall spans every column
        assert np.array_equal(np.flatnonzero(m.any(axis=1)), [24]) and m[24].all()

    def test_plane_below_the_camera(self):
        # 0.3 m down at 3 m: v = cy + fy * 0.3 / 3 = 29 on every column (the wall is at depth 3)
        m = scan_pixel_mask(wall_scan(3.0, -0.3), CAM, UPRIGHT)
        assert np.array_equal(np.flatnonzero(m.any(axis=1)), [29]) and m[29].all()

    def test_elevation_raises_the_curve(self):
        # beams rising at atan(0.1): a beam at bearing a meets the wall 3 / cos(a) away, 0.3 / cos(a)
        # up, at depth 3: row 24 - 5 / cos(a), column cx + fx tan(a)
        m = scan_pixel_mask(wall_scan(3.0, 0.0), CAM, UPRIGHT, elevation_rad=np.arctan(0.1))
        for u in (10, 25, 40, 55, 70):
            a = np.arctan((u - CAM.cx) / CAM.fx)
            assert m[:, u].any() and abs(np.flatnonzero(m[:, u]).mean() - (24 - 5 / np.cos(a))) <= 1.0
        assert not m[24].any()

    def test_gaps_and_jumps_are_not_joined(self):
        s = wall_scan(3.0, 0.0, beams=13)  # 10 deg between beams: a few pixels apart
        r = s.ranges_m.copy()
        r[6] = np.nan
        m = scan_pixel_mask(LaserScan(s.angle_min_rad, s.angle_increment_rad, r, s.origin_level, 1.0), CAM, UPRIGHT)
        u_left, u_right = (CAM.fx * np.tan(np.radians(a)) + CAM.cx for a in (-10, 10))
        gap = np.arange(int(np.ceil(u_left)) + 1, int(np.floor(u_right)))
        assert not m[24, gap].any() and m[24, int(round(u_left))] and m[24, int(round(u_right))]
        low = wall_scan(3.0, -0.3, beams=13)  # the plane 0.3 m down: row 29 at 3 m, row 26.5 at 6 m
        r = low.ranges_m.copy()
        r[7:] *= 2.0  # an occlusion edge between beams 6 and 7
        # bearings count counter-clockwise (+y is left): bearing a is column cx - fx tan(a)
        u6, u7 = (int(round(CAM.cx - CAM.fx * np.tan(np.radians(a)))) for a in (0, 10))
        m = scan_pixel_mask(
            LaserScan(low.angle_min_rad, low.angle_increment_rad, r, low.origin_level, 1.0), CAM, UPRIGHT
        )
        assert not m[:, u7 + 1 : u6].any() and m[29, u6] and m[26:28, u7].any()
        joined = scan_pixel_mask(
            LaserScan(low.angle_min_rad, low.angle_increment_rad, r, low.origin_level, 1.0), CAM, UPRIGHT, max_jump=1.5
        )
        assert joined[:, u7 + 1 : u6].any(axis=0).all()

    def test_no_return_and_bad_rotation(self):
        s = wall_scan(3.0, 0.0)
        empty = LaserScan(s.angle_min_rad, s.angle_increment_rad, np.full(121, np.nan), s.origin_level, 1.0)
        assert not scan_pixel_mask(empty, CAM, UPRIGHT).any()
        with pytest.raises(ValueError, match="R_level_cam"):
            scan_pixel_mask(s, CAM, np.eye(2))

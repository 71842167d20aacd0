"""geometry.surface: the extruded reference surface in the level frame (the files: tests/tasks/test_export.py)."""

import numpy as np
import pytest

from laserline.geometry.camera import PinholeCamera
from laserline.geometry.gravity import R_level_cam_from_gravity
from laserline.geometry.scan import LaserScan
from laserline.geometry.surface import extruded_surface


class TestExtrudedSurface:
    def test_known_wall(self):
        cam = PinholeCamera(50.0, 50.0, 39.5, 29.5, 80, 60)
        R = R_level_cam_from_gravity(np.array([0.0, 1.0, 0.0]))
        a = np.radians(np.linspace(-30, 30, 61))  # a wall 3 m ahead, inside the +-38.3 deg view
        scan = LaserScan(float(a[0]), float(a[1] - a[0]), 3.0 / np.cos(a), np.zeros(3), 1.0)
        v, f = extruded_surface(scan, cam, R, camera_height_m=1.5, max_height_m=10.0)
        assert v.shape == (122, 3) and f.shape == (120, 3)
        assert np.allclose(v[0::2, 2], -1.5) and np.allclose(v[:, 0], 3.0)
        # the top row (v = 0) rises cy / fy per metre of depth: at 3 m ahead, 3 * 29.5 / 50 up
        mid = 2 * 30 + 1
        assert v[mid, 2] == pytest.approx(3 * 29.5 / 50, rel=1e-4)  # (its column, 40, is 0.5 px off the axis)
        # capped: at most max_height_m above the floor
        v2, _ = extruded_surface(scan, cam, R, camera_height_m=1.5, max_height_m=1.0)
        assert np.allclose(v2[1::2, 2], -0.5)
        # beams outside the view are left out; faces face the camera (normals towards -x)
        wide = LaserScan(-np.pi / 2, np.pi / 60, np.full(61, 3.0), np.zeros(3), 1.0)
        v3, f3 = extruded_surface(wide, cam, R, 1.5)
        assert 0 < len(v3) < 122 and len(f3) == len(v3) - 2
        n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        assert (n[:, 0] < 0).all()

import numpy as np
import pytest

from laserline.geometry.camera import PinholeCamera
from laserline.geometry.normals import gupta_normals

CAM = PinholeCamera(200.0, 200.0, 79.5, 59.5, 160, 120)


def plane_depth(normal, offset):
    """Depth of the plane n . p = offset seen by CAM."""
    rays = CAM.pixel_rays()
    return offset / (rays @ np.asarray(normal, float))


class TestGuptaNormals:
    def test_tilted_plane_known_answer(self):
        n = np.array([0.2, -0.5, 1.0])
        n /= np.linalg.norm(n)
        N = gupta_normals(plane_depth(n, 2.0), None, CAM, radius=3)
        assert np.allclose(N.reshape(-1, 3), n, atol=1e-9)

    def test_oriented_away_from_camera(self):
        n = np.array([0.0, -0.6, -0.8])  # a plane whose normal faces the camera
        depth = plane_depth(-n, 2.0)
        N = gupta_normals(depth, None, CAM, radius=3)
        points = CAM.back_project(depth)
        assert np.all(np.sum(N * points, axis=-1) > 0)

    def test_missing_pixels_are_left_out_of_the_fit(self):
        n = np.array([0.0, 0.0, 1.0])
        depth = plane_depth(n, 3.0)
        missing = np.zeros(depth.shape, bool)
        missing[::2, ::3] = True
        depth_with_junk = np.where(missing, 0.5, depth)  # junk only where marked missing
        N = gupta_normals(depth_with_junk, missing, CAM, radius=4)
        assert np.allclose(N[10:-10, 10:-10].reshape(-1, 3), n, atol=1e-9)

    def test_no_data_gives_nan(self):
        N = gupta_normals(np.zeros((120, 160)), None, CAM, radius=2)
        assert np.isnan(N).all()

    def test_bad_shapes_raise(self):
        with pytest.raises(ValueError, match="depth_m must be"):
            gupta_normals(np.ones((10, 10)), None, CAM)
        with pytest.raises(ValueError, match="missing must"):
            gupta_normals(np.ones((120, 160)), np.zeros((5, 5), bool), CAM)

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from laserline.geometry.camera import NYU_COLOR_CAMERA, PinholeCamera


class TestPinholeCamera:
    def test_nyu_intrinsics_are_zero_based(self):
        assert NYU_COLOR_CAMERA.cx == pytest.approx(325.58244941119034 - 1)
        assert NYU_COLOR_CAMERA.cy == pytest.approx(253.73616633400465 - 1)

    @settings(max_examples=30, deadline=None)
    @given(st.floats(0.2, 9.0), st.integers(0, 639), st.integers(0, 479))
    def test_back_project_then_project_round_trips(self, depth, u, v):
        cam = NYU_COLOR_CAMERA
        d = np.zeros((cam.height, cam.width))
        d[v, u] = depth
        p = cam.back_project(d)[v, u]
        uv, z = cam.project(p)
        assert uv == pytest.approx([u, v], abs=1e-9)
        assert z == pytest.approx(depth)

    def test_resize_keeps_pixel_centres_on_the_same_rays(self):
        cam = PinholeCamera(500.0, 510.0, 319.5, 239.5, 640, 480)
        small = cam.resize(320, 240)
        # pixel (0, 0) of the small image covers big pixels 0..1: its centre is big (0.5, 0.5)
        ray_small = small.pixel_rays()[0, 0]
        ray_big = np.array([(0.5 - cam.cx) / cam.fx, (0.5 - cam.cy) / cam.fy, 1.0])
        assert ray_small == pytest.approx(ray_big)

    def test_crop_shifts_the_principal_point(self):
        c = NYU_COLOR_CAMERA.crop(40, 45, 560, 425)
        assert (c.cx, c.cy, c.width, c.height) == pytest.approx(
            (NYU_COLOR_CAMERA.cx - 40, NYU_COLOR_CAMERA.cy - 45, 560, 425)
        )

    def test_wrong_depth_shape_raises(self):
        with pytest.raises(ValueError, match="depth must be"):
            NYU_COLOR_CAMERA.back_project(np.zeros((10, 10)))

"""Gravity and floor on the real NYU frames of ../shared/fixtures/nyu."""

import cv2
import numpy as np
import pytest

from laserline.geometry.camera import NYU_COLOR_CAMERA
from laserline.geometry.frame_geometry import frame_geometry
from laserline.geometry.gravity import angle_between_deg

from ..conftest import shared_path


def load(name_depth: str, name_raw: str, scale: float):
    d = cv2.imread(str(shared_path("fixtures", "nyu", name_depth)), cv2.IMREAD_UNCHANGED).astype(np.float64) / scale
    r = cv2.imread(str(shared_path("fixtures", "nyu", name_raw)), cv2.IMREAD_UNCHANGED).astype(np.float64) / scale
    return d, r


@pytest.mark.parametrize(
    "depth,raw,scale,camera",
    [
        ("labeled_0001/depth_0.1mm.png", "labeled_0001/rawdepth_0.1mm.png", 10000.0, NYU_COLOR_CAMERA),
        (
            "rcnn_demo/depth_crop_mm.png",
            "rcnn_demo/rawdepth_crop_mm.png",
            1000.0,
            NYU_COLOR_CAMERA.crop(40, 45, 560, 425),
        ),
    ],
)
def test_real_frames_give_an_upright_gravity_and_a_floor(depth, raw, scale, camera):
    d, r = load(depth, raw, scale)
    assert d.shape == (camera.height, camera.width)
    geom = frame_geometry(d, r, camera)
    g = geom.gravity.gravity_cam
    assert geom.gravity.rule in ("gupta", "gupta+floor_plane")
    if geom.gravity.gupta_gravity_cam is not None:  # the floor plane agreed with Gupta to 5 deg
        assert angle_between_deg(g, geom.gravity.gupta_gravity_cam) < 5
    assert angle_between_deg(g, [0, 1, 0]) < 30  # a hand-held Kinect, roughly upright
    assert g[1] > 0.8
    assert 0.9 < geom.floor.camera_height_m < 2.0

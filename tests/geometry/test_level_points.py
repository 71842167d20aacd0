"""LevelPoints: the heights and points of a depth map's pixels in the level frame, computed as
back_project_level would (to round-off), and the floor search and the laser-plane cut giving
the same answers from them as from the full point arrays."""

import numpy as np
import pytest

from laserline.geometry.camera import PinholeCamera
from laserline.geometry.floor import estimate_floor, refine_up_with_floor
from laserline.geometry.gravity import LevelPoints, R_level_cam_from_gravity, back_project_level
from laserline.geometry.scan import plane_crossings

from .helpers import box_room_depth, rotation

CAM = PinholeCamera(260.0, 255.0, 161.3, 118.7, 320, 240)


@pytest.fixture(scope="module")
def room():
    """A box room seen by a tilted camera 1.4 m above the floor, with holes in the depth."""
    R = rotation(-25, 7)
    depth = box_room_depth(CAM, R, np.array([1.0, 2.0, 1.4]), (5.0, 4.0, 2.8))
    depth[100:130, 50:90] = 0.0
    g = R.T @ np.array([0.0, 0.0, -1.0])
    R_lc = R_level_cam_from_gravity(g)
    return depth, R_lc


def test_heights_and_points_are_back_project_levels(room):
    depth, R = room
    P = back_project_level(depth, CAM, R)
    valid = depth > 0
    cloud = LevelPoints.from_depth(depth, valid, CAM, R)
    assert cloud.grid_shape is None and len(cloud) == valid.sum()
    np.testing.assert_allclose(cloud.heights_m, P[valid][:, 2], rtol=0, atol=1e-12)
    pick = np.zeros(len(cloud), bool)
    pick[::7] = True
    np.testing.assert_allclose(cloud.points(pick), P[valid][pick], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(cloud.points(np.flatnonzero(pick)), cloud.points(pick))
    grid = LevelPoints.from_depth(depth, None, CAM, R)
    assert grid.grid_shape == depth.shape
    np.testing.assert_allclose(grid.heights_m.reshape(depth.shape), P[..., 2], rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        grid.points(np.array([0, 5, CAM.width * 3 + 2])),
        P.reshape(-1, 3)[[0, 5, CAM.width * 3 + 2]],
        rtol=0,
        atol=1e-12,
    )


def test_from_points_keeps_the_points():
    P = np.random.default_rng(0).normal(size=(50, 3))
    cloud = LevelPoints.from_points(P)
    np.testing.assert_array_equal(cloud.heights_m, P[:, 2])
    np.testing.assert_array_equal(cloud.points(P[:, 0] > 0), P[P[:, 0] > 0])


def test_the_floor_is_the_same_from_level_points_as_from_points(room):
    depth, R = room
    valid = depth > 0
    P = back_project_level(depth, CAM, R)[valid]
    up = np.where(np.abs(P[:, 2] + 1.4) < 0.01, 1.0, 0.0)  # vertical normals on the floor, horizontal elsewhere
    a, b = estimate_floor(P, up), estimate_floor(LevelPoints.from_depth(depth, valid, CAM, R), up)
    assert a.rule == b.rule == "dominant_plane" and (a.support_px, a.flags) == (b.support_px, b.flags)
    assert b.camera_height_m == pytest.approx(1.4, abs=1e-3)
    assert abs(a.camera_height_m - b.camera_height_m) < 1e-12
    ra = refine_up_with_floor(P, up, a.camera_height_m)
    rb = refine_up_with_floor(LevelPoints.from_depth(depth, valid, CAM, R), up, b.camera_height_m)
    assert ra[2] == rb[2] and abs(ra[1] - rb[1]) < 1e-12 and np.abs(ra[0] - rb[0]).max() < 1e-12


def test_the_laser_plane_cut_is_the_same_from_level_points(room):
    depth, R = room
    valid = depth > 0
    a = plane_crossings(back_project_level(depth, CAM, R), valid, -0.6)
    b = plane_crossings(LevelPoints.from_depth(depth, None, CAM, R), valid, -0.6)
    assert len(a) > 100 and a.shape == b.shape
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)


def test_the_plane_cut_needs_every_pixel(room):
    depth, R = room
    with pytest.raises(ValueError, match="every pixel"):
        plane_crossings(LevelPoints.from_depth(depth, depth > 0, CAM, R), depth > 0, -0.6)


def test_points_without_a_finite_depth_are_left_out_of_the_floor_as_before(room):
    depth, R = room
    depth = depth.copy()
    depth[200:210, :] = np.nan  # NaN depth in pixels the caller still counts as valid
    depth[210:212, :] = np.inf
    valid = depth != 0
    P = back_project_level(depth, CAM, R)[valid]
    up = np.where(np.abs(P[:, 2] + 1.4) < 0.01, 1.0, 0.0)
    cloud = LevelPoints.from_depth(depth, valid, CAM, R)
    a, b = estimate_floor(P, up), estimate_floor(cloud, up)
    assert (a.rule, a.support_px, a.confidence) == (b.rule, b.support_px, b.confidence)
    assert abs(a.camera_height_m - b.camera_height_m) < 1e-12
    sub = cloud.subset(np.isfinite(cloud.heights_m))
    assert len(sub) == np.isfinite(P).all(axis=1).sum()
    np.testing.assert_allclose(sub.points(np.ones(len(sub), bool)), P[np.isfinite(P).all(axis=1)], rtol=0, atol=1e-12)

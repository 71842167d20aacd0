import numpy as np
import pytest

from laserline.geometry.camera import NYU_COLOR_CAMERA, PinholeCamera
from laserline.geometry.gravity import R_level_cam_from_gravity
from laserline.geometry.reference import render_reference_depth
from laserline.geometry.reference_check import extruded_scan_mesh
from laserline.geometry.scan import LaserScan

from .helpers import rotation


def ray_cast_reference(scan, camera, R_level_cam, max_depth):
    """open3d cast of the extruded polyline from the camera at the level-frame origin."""
    from laserline.synth.raycast import MeshScene

    scene = MeshScene([extruded_scan_mesh(scan)])
    rays = camera.pixel_rays() @ np.asarray(R_level_cam).T  # camera z = 1: t_hit is depth
    t = scene.cast(np.zeros(3), rays)["t_hit"]
    return np.clip(np.where(np.isfinite(t), t, max_depth), 0.1, max_depth)


def random_scan(rng, full=False):
    n = 360 if full else 721
    inc = 2 * np.pi / n if full else np.radians(0.25)
    a0 = -np.pi if full else -inc * (n - 1) / 2
    r = 2.5 + 1.5 * np.sin(np.arange(n) * 0.05) + rng.uniform(-0.3, 0.3, n)
    return LaserScan(a0, inc, r, np.array([0.0, 0.0, -0.6]), 0.8, full)


class TestRenderReferenceDepth:
    def test_circle_known_answer(self):
        cam = PinholeCamera(200.0, 200.0, 99.5, 79.5, 200, 160)
        scan = LaserScan(-np.pi, 2 * np.pi / 3600, np.full(3600, 3.0), np.zeros(3), 0.8, True)
        R = R_level_cam_from_gravity([0, 1, 0])
        ref = render_reference_depth(scan, cam, R, 0.1, 100.0)
        rays = cam.pixel_rays()
        expected = 3.0 / np.hypot(rays[..., 0], 1.0)  # horizontal distance 3 m, chord error tiny
        assert np.max(np.abs(ref - expected)) < 3.0 * (1 - np.cos(np.pi / 3600)) + 1e-5

    @pytest.mark.parametrize("pitch,roll,full", [(0, 0, False), (-30, 8, False), (10, -10, True), (-35, 3, True)])
    def test_matches_an_independent_ray_cast(self, pitch, roll, full):
        rng = np.random.default_rng(abs(pitch + 100 * roll))
        scan = random_scan(rng, full)
        R_world_cam = rotation(pitch, roll)
        R_lc = R_level_cam_from_gravity(R_world_cam.T @ np.array([0.0, 0.0, -1.0]))
        cam = NYU_COLOR_CAMERA
        ref = render_reference_depth(scan, cam, R_lc, 0.1, 10.0)
        cast = ray_cast_reference(scan, cam, R_lc, 10.0)
        assert ref.shape == (480, 640) and np.isfinite(ref).all()
        assert np.max(np.abs(ref - cast)) <= 1e-3

    @pytest.mark.parametrize("origin", [(0.0, 0.0, -0.6), (0.1, 0.1, -0.6)])  # on the axis and off it
    def test_rays_that_are_not_finite_are_refused(self, origin):
        rng = np.random.default_rng(5)
        scan = random_scan(rng, full=True)
        scan = LaserScan(scan.angle_min_rad, scan.angle_increment_rad, scan.ranges_m, np.array(origin), 0.8, True)
        R = R_level_cam_from_gravity([0, 1, 0])
        bad_R = R.copy()
        bad_R[0, 0] = np.nan  # a gravity of NaN gives such a rotation
        with pytest.raises(ValueError, match="must be finite"):
            render_reference_depth(scan, NYU_COLOR_CAMERA, bad_R)
        bad_camera = PinholeCamera(float("nan"), 500.0, 320.0, 240.0, 64, 48)
        with pytest.raises(ValueError, match="fx, fy nonzero"):
            render_reference_depth(scan, bad_camera, R)

    def test_any_resolution(self):
        scan = random_scan(np.random.default_rng(0))
        R = R_level_cam_from_gravity([0, 0.9, 0.1])
        small = NYU_COLOR_CAMERA.resize(320, 256)
        ref = render_reference_depth(scan, small, R)
        assert np.max(np.abs(ref - ray_cast_reference(scan, small, R, 10.0))) <= 1e-3

    def test_beyond_the_span_the_edge_range_is_held(self):
        cam = PinholeCamera(100.0, 100.0, 99.5, 49.5, 200, 100)  # 90 deg field of view
        scan = LaserScan(-np.radians(10), np.radians(1), np.r_[np.full(10, 2.0), np.full(11, 4.0)], np.zeros(3), 0.8)
        ref = render_reference_depth(scan, cam, R_level_cam_from_gravity([0, 1, 0]))
        rays = cam.pixel_rays()[50]
        bearing = np.degrees(np.arctan2(-rays[:, 0], 1.0))
        left = bearing > 12
        assert ref[50, left] == pytest.approx(4.0 / np.hypot(rays[left, 0], 1.0), abs=1e-5)

    def test_rejects_nan(self):
        scan = random_scan(np.random.default_rng(0))
        bad = LaserScan(
            scan.angle_min_rad, scan.angle_increment_rad, np.r_[np.nan, scan.ranges_m[1:]], scan.origin_level, 0.8
        )
        with pytest.raises(ValueError, match="without NaN"):
            render_reference_depth(bad, NYU_COLOR_CAMERA, np.eye(3))

    @pytest.mark.parametrize("full", [True, False])
    def test_laser_off_the_camera_axis_matches_an_independent_ray_cast(self, full):
        # KITTI: the Velodyne sits 0.27 m behind, 6 cm right of and 7 cm above camera 2
        kitti = PinholeCamera(721.5377, 721.5377, 609.5593, 172.854, 1242, 375)
        rng = np.random.default_rng(7)
        n = 1800 if full else 721
        inc = 2 * np.pi / n if full else np.radians(0.25)
        a0 = -np.pi if full else -inc * (n - 1) / 2
        r = 8 + 4 * np.sin(np.arange(n) * 0.03) + rng.uniform(-0.05, 0.05, n)
        r[300:320] = 3.0  # a car in front: occlusion steps, seen from a point that is not the laser
        scan = LaserScan(a0, inc, r, np.array([-0.27, -0.06, 0.07]), 1.73, full)
        R_lc = R_level_cam_from_gravity(rotation(-3, 1).T @ np.array([0.0, 0.0, -1.0]))
        ref = render_reference_depth(scan, kitti, R_lc, 0.1, 80.0)
        cast = ray_cast_reference(scan, kitti, R_lc, 80.0)
        assert np.max(np.abs(ref - cast)) <= 1e-3

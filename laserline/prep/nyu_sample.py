"""One NYU frame -> one sample: gravity, floor, laser scans and reference depth maps."""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from ..geometry.camera import PinholeCamera
from ..geometry.floor import FloorEstimate, estimate_floor, refine_up_with_floor
from ..geometry.gravity import GravityEstimate, R_level_cam_from_gravity, estimate_gravity
from ..geometry.normals import gupta_normals
from ..geometry.reference import render_reference_depth
from ..geometry.scan import LaserScan, SensorModel, filter_scan, simulate_scan_from_depth

__all__ = ["FrameGeometry", "LaserSample", "frame_geometry", "laser_sample", "resize_image", "resize_depth"]


@dataclass
class FrameGeometry:
    """What the laser does not change: gravity, level frame, floor, and the level-frame points."""

    gravity: GravityEstimate
    R_level_cam: np.ndarray
    floor: FloorEstimate
    points_level: np.ndarray  # (H, W, 3)
    valid: np.ndarray  # (H, W) bool: depth available for the scan simulation
    timings_s: dict = field(default_factory=dict)

    @property
    def flags(self) -> tuple[str, ...]:
        return self.gravity.flags + self.floor.flags


@dataclass
class LaserSample:
    """The laser-dependent part of a sample at one height."""

    height_m: float
    scan: LaserScan  # raw simulated scan (NaN = no return)
    scan_filtered: LaserScan
    reference_m: np.ndarray  # (H, W) float32 at the frame's resolution
    timings_s: dict = field(default_factory=dict)


def frame_geometry(
    depth_m: np.ndarray,
    raw_depth_m: np.ndarray,
    camera: PinholeCamera,
    camera_height_m: float | None = None,
    normal_radius: int = 10,
    refine_with_floor: bool = True,
) -> FrameGeometry:
    """Gupta normals (on the filled depth, raw holes left out), checked gravity, and the floor.

    With ``refine_with_floor``, where the floor is found as a well-supported plane, gravity is
    taken from that plane's normal (see geometry.floor.refine_up_with_floor) and Gupta's
    own answer is kept in ``gravity.gupta_gravity_cam``."""
    t0 = time.perf_counter()
    missing = ~(np.asarray(raw_depth_m) > 0)
    normals = gupta_normals(depth_m, missing, camera, normal_radius)
    t1 = time.perf_counter()
    gravity = estimate_gravity(normals)
    t2 = time.perf_counter()
    depth = np.asarray(depth_m, dtype=np.float64)
    valid_raw = ~missing
    rays = camera.pixel_rays().reshape(-1, 3)
    R = R_level_cam_from_gravity(gravity.gravity_cam)
    points_level = (rays @ R.T).reshape(depth.shape + (3,)) * depth[..., None]
    valid_points = points_level[valid_raw]
    normals_up = normals[valid_raw] @ R[2]
    floor = estimate_floor(valid_points, normals_up, camera_height_m)
    if refine_with_floor and floor.rule == "dominant_plane":
        refined = refine_up_with_floor(valid_points, normals_up, floor.camera_height_m)
        if refined is not None:
            up_level, height, _ = refined
            g_floor = -(R.T @ up_level)
            gravity = replace(gravity, gravity_cam=g_floor, rule=gravity.rule + "+floor_plane", gupta_gravity_cam=gravity.gravity_cam)
            R = R_level_cam_from_gravity(g_floor)
            points_level = (rays @ R.T).reshape(depth.shape + (3,)) * depth[..., None]
            floor = replace(floor, camera_height_m=height)
    t3 = time.perf_counter()
    return FrameGeometry(
        gravity, R, floor, points_level, depth > 0, {"normals": t1 - t0, "gravity": t2 - t1, "floor": t3 - t2}
    )


def laser_sample(
    geom: FrameGeometry,
    camera: PinholeCamera,
    height_m: float,
    sensor: SensorModel,
    rng: np.random.Generator,
    median_window: int = 5,
    min_depth_m: float = 0.1,
    max_depth_m: float = 10.0,
) -> LaserSample:
    """Simulate the scan at height_m above the floor, filter it, render the reference depth.

    Raises NoReturnsError when the laser plane meets nothing. ``timings_s`` gets "scan" and
    "render" added (seconds)."""
    t0 = time.perf_counter()
    scan = simulate_scan_from_depth(geom.points_level, geom.valid, geom.floor.camera_height_m, height_m, sensor, rng)
    filtered = filter_scan(scan, median_window)
    t1 = time.perf_counter()
    ref = render_reference_depth(filtered, camera, geom.R_level_cam, min_depth_m, max_depth_m)
    t2 = time.perf_counter()
    return LaserSample(height_m, scan, filtered, ref, {"scan": t1 - t0, "render": t2 - t1})


def resize_image(rgb: np.ndarray, width: int, height: int) -> np.ndarray:
    """Area-averaged resize of an (H, W, 3) uint8 image."""
    return cv2.resize(rgb, (width, height), interpolation=cv2.INTER_AREA)


def resize_depth(depth: np.ndarray, width: int, height: int) -> np.ndarray:
    """Nearest-neighbour resize of a depth map, so 0 (missing) never blends into valid depth."""
    return cv2.resize(np.asarray(depth, np.float32), (width, height), interpolation=cv2.INTER_NEAREST)

"""Reference depth: a scan extruded along gravity, rendered exactly into a camera.

The filtered scan is a polyline in the horizontal plane (beam end points joined in beam order).
Extruded along gravity it becomes a vertical surface of infinite height; each pixel's viewing
ray meets it where the ray's horizontal projection meets the polyline, so the depth has a closed
form per pixel. Beyond the scan's angular span the nearest edge beam's range is held (an arc).
"""

from __future__ import annotations

import numpy as np

from .camera import PinholeCamera
from .scan import LaserScan

__all__ = ["render_reference_depth", "pixel_rays_level"]


def pixel_rays_level(camera: PinholeCamera, R_level_cam: np.ndarray) -> np.ndarray:
    """(H, W, 3) each pixel's ray (camera z = 1) expressed in the level frame."""
    return camera.pixel_rays() @ np.asarray(R_level_cam, dtype=np.float64).T


def render_reference_depth(
    scan: LaserScan,
    camera: PinholeCamera,
    R_level_cam: np.ndarray,
    min_depth_m: float = 0.1,
    max_depth_m: float = 10.0,
) -> np.ndarray:
    """(H, W) float32 camera-z depth of the extruded scan surface, clipped to [min, max] depth.

    scan: filtered (no NaN) scan whose origin lies on the camera's vertical axis (origin x, y = 0),
    as NYU's simulated laser does. Every pixel gets a value: rays that never reach the surface in
    front of the camera (straight up or down) get max_depth_m.
    """
    r = np.asarray(scan.ranges_m, dtype=np.float64)
    if not np.isfinite(r).all():
        raise ValueError("render_reference_depth needs a filtered scan without NaN (see filter_scan)")
    if np.any(r <= 0):
        raise ValueError("scan ranges must be positive")
    origin = np.asarray(scan.origin_level, dtype=np.float64)
    if np.hypot(origin[0], origin[1]) > 1e-9:
        raise ValueError(
            f"laser origin {origin[:2]} is off the camera's vertical axis; this renderer needs it on the axis"
        )
    d = pixel_rays_level(camera, R_level_cam)
    horiz = np.hypot(d[..., 0], d[..., 1])
    phi = np.arctan2(d[..., 1], d[..., 0])
    theta0, inc, n = scan.angle_min_rad, scan.angle_increment_rad, len(r)

    f = (phi - theta0) / inc
    if scan.full_circle:
        f = np.mod(f, n)
        i = np.floor(f).astype(np.int64) % n
        j = (i + 1) % n
        inside = np.ones(phi.shape, bool)
    else:
        i = np.clip(np.floor(f).astype(np.int64), 0, max(n - 2, 0))
        j = np.minimum(i + 1, n - 1)
        inside = (f >= 0) & (f <= n - 1)
    ti = theta0 + inc * i
    tj = ti + inc
    ri, rj = r[i], r[j]
    # Horizontal distance to the chord between beams i and j along bearing phi:
    # s = ri rj sin(tj - ti) / (ri sin(phi - ti) + rj sin(tj - phi)).
    with np.errstate(divide="ignore", invalid="ignore"):
        s = ri * rj * np.sin(inc) / (ri * np.sin(phi - ti) + rj * np.sin(tj - phi))
    if not scan.full_circle:
        s = np.where(inside, s, np.where(f < 0, r[0], r[-1]))
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = s / horiz
    depth = np.where(np.isfinite(depth) & (depth > 0), depth, max_depth_m)
    return np.clip(depth, min_depth_m, max_depth_m).astype(np.float32)

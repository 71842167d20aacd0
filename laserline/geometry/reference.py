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
    R = np.asarray(R_level_cam, dtype=np.float64)
    # Level-frame horizontal ray components: linear in the pixel's x = (u - cx)/fx and
    # y = (v - cy)/fy, so two broadcasts instead of a per-pixel matrix product.
    # Per-pixel work is float32: a bearing off by ~1e-7 rad only picks the neighbouring chord
    # at a beam's end point, where both chords meet, and the depth ratio is good to ~1e-7
    # relative (1 um at 10 m); the tests hold it to the ray cast within 1 mm.
    x = (np.arange(camera.width) - camera.cx) / camera.fx
    y = (np.arange(camera.height) - camera.cy) / camera.fy
    dx = (R[0, 0] * x[None, :]).astype(np.float32) + (R[0, 1] * y + R[0, 2]).astype(np.float32)[:, None]
    dy = (R[1, 0] * x[None, :]).astype(np.float32) + (R[1, 1] * y + R[1, 2]).astype(np.float32)[:, None]
    theta0, inc, n = scan.angle_min_rad, scan.angle_increment_rad, len(r)

    # Chord k joins beam end points P_k and P_k+1. A ray t * d (camera z = 1, so t is the depth)
    # meets its line where cross(P_k, P_k+1) = t cross(d, P_k+1 - P_k): per chord one constant
    # and one edge vector, per pixel one ratio.
    theta = theta0 + inc * np.arange(n)
    P = np.stack([r * np.cos(theta), r * np.sin(theta)], axis=-1)
    Q = np.roll(P, -1, axis=0)  # the next end point (wrapping, used by full-circle scans)
    chord_c = (P[:, 0] * Q[:, 1] - P[:, 1] * Q[:, 0]).astype(np.float32)
    chord_ex, chord_ey = (Q[:, 0] - P[:, 0]).astype(np.float32), (Q[:, 1] - P[:, 1]).astype(np.float32)

    f = (np.arctan2(dy, dx) - np.float32(theta0)) * np.float32(1.0 / inc)
    if scan.full_circle:
        i = np.floor(f).astype(np.intp) % n
        outside = None
    else:
        i = np.clip(f, 0, max(n - 2, 0)).astype(np.intp)  # truncation = floor on the clipped range
        outside = (f < 0) | (f > n - 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = chord_c[i] / (dx * chord_ey[i] - dy * chord_ex[i])
        if outside is not None and outside.any():
            # beyond the span: the edge beam's range held, an arc around the laser
            edge_r = np.where(f[outside] < 0, r[0], r[-1])
            depth[outside] = edge_r / np.hypot(dx[outside], dy[outside])
    depth[~(depth > 0) | ~np.isfinite(depth)] = max_depth_m  # rays that never reach the surface
    return np.clip(depth, np.float32(min_depth_m), np.float32(max_depth_m))

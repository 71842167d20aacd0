"""What the 3D export draws, in the level frame (geometry.gravity: origin at the camera centre,
+z up, +x the camera's forward axis on the horizontal plane, +y left; metres; the floor at
z = -camera_height_m): a depth map's point cloud, a scan's end points, and the surface the
reference depth is rendered from.

The extruded surface (``extruded_surface``): for each beam of the filtered scan whose end point
lies in the camera's horizontal view (its bearing falls in the image's columns, in front of the
camera), a vertical segment from the floor (z = -camera_height_m) up to where the image's top
row sees it (the top-row ray of its column, at its horizontal distance from the camera), at most
``max_height_m`` above the floor; consecutive kept beams are joined by two triangles (a strip).
Beyond the top of the view nothing of the surface is seen, so nothing is drawn.
"""

from __future__ import annotations

import numpy as np

from .camera import PinholeCamera
from .gravity import back_project_level
from .scan import LaserScan

__all__ = ["depth_cloud_level", "scan_points", "extruded_surface"]


def depth_cloud_level(
    depth_m: np.ndarray, camera: PinholeCamera, R_level_cam: np.ndarray, rgb: np.ndarray | None = None, stride: int = 1
) -> tuple[np.ndarray, np.ndarray | None]:
    """depth (H, W) metres (0 = missing) -> (points (N, 3) level frame, colours (N, 3) in [0, 1]
    or None): every ``stride``-th pixel in each direction that has depth, in row-major order."""
    depth = np.asarray(depth_m, np.float64)
    P = back_project_level(depth, camera, R_level_cam)
    keep = np.zeros(depth.shape, bool)
    keep[::stride, ::stride] = True
    keep &= depth > 0
    colours = None if rgb is None else np.asarray(rgb, np.float64)[keep] / 255.0
    return P[keep], colours


def scan_points(scan: LaserScan) -> np.ndarray:
    """(M, 3) level-frame end points of the scan's returns (NaN beams left out), beam order."""
    P = scan.points_level()
    return P[np.isfinite(P).all(axis=1)]


def extruded_surface(
    scan_filtered: LaserScan,
    camera: PinholeCamera,
    R_level_cam: np.ndarray,
    camera_height_m: float,
    max_height_m: float = 4.0,
) -> tuple[np.ndarray, np.ndarray]:
    """The filtered scan extruded along gravity inside the camera's view (see the module doc).

    Returns (vertices (2K, 3) level frame: bottom of kept beam k at 2k, top at 2k + 1; faces
    (F, 3) int, counter-clockwise seen from the camera's side for a scan whose beams turn
    counter-clockwise), F = 2 x the joined pairs."""
    r = np.asarray(scan_filtered.ranges_m, np.float64)
    a = scan_filtered.angles_rad
    o = np.asarray(scan_filtered.origin_level, np.float64)
    R = np.asarray(R_level_cam, np.float64)
    end = np.stack([o[0] + r * np.cos(a), o[1] + r * np.sin(a), np.zeros_like(r)], axis=-1)
    ok = np.isfinite(r) & (r > 0)
    uv, z = camera.project(end @ R)  # level -> camera -> pixels
    u = uv[:, 0]
    keep = ok & (z > 0) & (u >= -0.5) & (u <= camera.width - 0.5)
    idx = np.flatnonzero(keep)
    if len(idx) < 2:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    # the top row's ray in each kept beam's column: its rise per metre of horizontal travel
    col = np.clip(np.round(u[idx]), 0, camera.width - 1).astype(np.int64)
    xs, ys = camera.normalized_coordinates()
    x = xs[col]
    ray = np.stack([x, np.full_like(x, ys[0]), np.ones_like(x)], axis=-1) @ R.T
    with np.errstate(invalid="ignore", divide="ignore"):
        rise = ray[:, 2] / np.hypot(ray[:, 0], ray[:, 1])
    horizontal = np.hypot(end[idx, 0], end[idx, 1])
    floor_z = -float(camera_height_m)
    top = np.minimum(np.where(np.isfinite(rise), horizontal * rise, np.inf), floor_z + max_height_m)
    top = np.maximum(top, floor_z)
    verts = np.empty((2 * len(idx), 3))
    verts[0::2] = end[idx]
    verts[0::2, 2] = floor_z
    verts[1::2] = end[idx]
    verts[1::2, 2] = top
    n = len(r)
    pos = np.arange(len(idx))
    nxt_beam = (idx + 1) % n if scan_filtered.full_circle else idx + 1
    joined = np.isin(nxt_beam, idx)
    k = pos[joined]
    k2 = np.searchsorted(idx, nxt_beam[joined])
    b0, t0, b1, t1 = 2 * k, 2 * k + 1, 2 * k2, 2 * k2 + 1
    faces = np.concatenate([np.stack([b0, t0, b1], axis=-1), np.stack([t0, t1, b1], axis=-1)])
    return verts, faces.astype(np.int64)

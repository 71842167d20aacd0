"""Independent checks of the reference renderer (pure numpy; used by tests and benchmarks).

``extruded_scan_mesh`` builds the extruded scan as vertical quads for a ray caster (open3d);
``chord_cast_depth`` intersects rays with every chord in float64 by brute force. Neither shares
code with ``reference.render_reference_depth``, which bins chords by bearing.
"""

from __future__ import annotations

import numpy as np

from .scan import LaserScan

__all__ = ["extruded_scan_mesh", "chord_cast_depth"]


def _chords(scan: LaserScan) -> tuple[np.ndarray, np.ndarray]:
    P = scan.points_level()[:, :2]
    return (P, np.roll(P, -1, axis=0)) if scan.full_circle else (P[:-1], P[1:])


def extruded_scan_mesh(scan: LaserScan, half_height_m: float = 200.0) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3), faces (F, 3)): one vertical quad (two triangles) per chord of a filtered
    scan, neighbouring quads sharing their edge (watertight)."""
    p = scan.points_level()[:, :2]
    if scan.full_circle:
        p = np.vstack([p, p[:1]])
    n = len(p)
    verts = np.vstack([np.c_[p, np.full(n, -half_height_m)], np.c_[p, np.full(n, half_height_m)]])
    i = np.arange(n - 1)
    return verts, np.vstack([np.c_[i, i + 1, n + i], np.c_[i + 1, n + i + 1, n + i]])


def chord_cast_depth(
    scan: LaserScan, rays_level: np.ndarray, min_depth_m: float = 0.1, max_depth_m: float = 80.0
) -> np.ndarray:
    """(N,) nearest hit of each level-frame ray (N, 3), camera z = 1 so the hit parameter is the
    depth, on every chord of the scan, in float64; clipped like the renderer (no hit: max)."""
    A, B = _chords(scan)
    E = B - A
    dx, dy = rays_level[:, 0:1], rays_level[:, 1:2]
    with np.errstate(divide="ignore", invalid="ignore"):
        den = dx * E[:, 1] - dy * E[:, 0]
        t = (A[:, 0] * E[:, 1] - A[:, 1] * E[:, 0]) / den
        s = (A[:, 0] * dy - A[:, 1] * dx) / den
    t = np.where((t > 0) & (s >= 0) & (s <= 1), t, np.inf).min(axis=1)
    return np.clip(np.where(np.isfinite(t), t, max_depth_m), min_depth_m, max_depth_m)

"""Velodyne sweeps: projection into a camera for ground truth, the 2D scan band, rings.

Pure numpy. Points are (N, 3) metres in the Velodyne frame (x forward, y left, z up); a sweep
stores its 64 rings one after another, each one counter-clockwise turn, so a ring ends where
the azimuth wraps from +pi back to -pi.
"""

from __future__ import annotations

import numpy as np

from .scan import LaserScan, scan_from_segments

__all__ = [
    "project_to_depth",
    "polar_angles_deg",
    "band_mask",
    "recover_rings",
    "ring_nearest_polar",
    "scan_from_ring",
    "COLLAPSE_RULES",
]

COLLAPSE_RULES = ("ring", "nearest", "median")


def project_to_depth(points: np.ndarray, P_image_velo: np.ndarray, width: int, height: int) -> np.ndarray:
    """Camera-z depth map (H, W) float32 of a sweep, 0 where no point lands.

    Each point goes through P (3, 4) to (u, v) = (p0/p2, p1/p2) and depth p2; points with
    depth <= 0 (behind the camera) are dropped; pixels take the *rounded* (u, v), the rule that
    matches the official benchmark's velodyne_raw maps best on the fixture frame (monodepth2's
    round-then-minus-one and floor both match fewer pixels); the nearest point wins a pixel.
    """
    X = np.asarray(np.asarray(points)[:, :3], dtype=np.float64)  # x, y, z only (not the reflectance)
    uvw = X @ P_image_velo[:, :3].T
    # The translation is added to the points in front only, in place (the same sums): about half
    # of a sweep is behind the camera, and a new (N, 3) array of the sums costs more than the product.
    front = uvw[:, 2] + P_image_velo[2, 3] > 0
    uvw = np.compress(front, uvw, axis=0)  # = uvw[front], several times faster
    uvw += P_image_velo[:, 3]
    z = uvw[:, 2]
    u = np.round(uvw[:, 0] / z).astype(np.int64)
    v = np.round(uvw[:, 1] / z).astype(np.int64)
    inside = (u >= 0) & (u < width) & (v >= 0) & (v < height)
    u, v, z = u[inside], v[inside], z[inside]
    depth = np.zeros((height, width), np.float32)
    order = np.argsort(-z, kind="stable")  # far first, so the nearest is written last
    depth[v[order], u[order]] = z[order]
    return depth


def polar_angles_deg(points: np.ndarray) -> np.ndarray:
    """Angle of each point from the Velodyne's up axis (+z), degrees: 90 = horizontal."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.degrees(np.arccos(np.clip(_cos_polar(points), -1.0, 1.0)))


def _cos_polar(points: np.ndarray) -> np.ndarray:
    """z / |p| of each point (N,): the cosine of its polar angle (NaN at the origin)."""
    X = np.asarray(points, dtype=np.float64)
    x, y, z = X[:, 0], X[:, 1], X[:, 2]
    r = np.sqrt(x * x + y * y + z * z)  # = np.linalg.norm(X[:, :3], axis=1), bit for bit
    with np.errstate(invalid="ignore", divide="ignore"):
        return z / r


def band_mask(points: np.ndarray, centre_deg: float = 88.0, halfwidth_deg: float = 2.0) -> np.ndarray:
    """Points whose polar angle lies within centre +- halfwidth (the paper's 88 +- 2 deg).

    The angle is taken (arccos) only of the points whose cosine lies within a hundredth of a
    degree of the band: the same points as testing every one, at a fraction of the cost."""
    c = _cos_polar(points)
    margin = 0.01
    lo, hi = (
        np.cos(np.radians(min(180.0, centre_deg + halfwidth_deg + margin))),
        np.cos(np.radians(max(0.0, centre_deg - halfwidth_deg - margin))),
    )
    with np.errstate(invalid="ignore"):
        near = np.flatnonzero((c >= lo) & (c <= hi))
    out = np.zeros(len(c), bool)
    angle = np.degrees(np.arccos(np.clip(c[near], -1.0, 1.0)))
    out[near] = np.abs(angle - centre_deg) <= halfwidth_deg
    return out


def recover_rings(points: np.ndarray) -> np.ndarray:
    """Ring number of each point from the point order: a new ring starts where the azimuth
    drops by more than pi (the counter-clockwise turn wraps). Ring 0 may be a partial turn."""
    X = np.asarray(points, dtype=np.float64)
    x, y = X[:, 0], X[:, 1]
    # A drop of more than pi goes from an azimuth > 0 (y >= 0) to one < 0 (y <= 0): the azimuths
    # are taken at those steps only, not at every point.
    steps = np.flatnonzero((y[:-1] >= 0) & (y[1:] <= 0))
    drop = np.arctan2(y[steps + 1], x[steps + 1]) - np.arctan2(y[steps], x[steps])
    if len(X) == 0:
        return np.zeros(0, np.int64)
    starts = np.zeros(len(X) - 1, np.int64)
    starts[steps[drop < -np.pi]] = 1
    rings = np.zeros(len(X), np.int64)
    np.cumsum(starts, out=rings[1:])
    return rings


def ring_nearest_polar(
    points: np.ndarray, rings: np.ndarray, centre_deg: float = 88.0, mask: np.ndarray | None = None
) -> int:
    """The ring whose median polar angle is nearest centre_deg (among points in mask)."""
    sel = np.ones(len(rings), bool) if mask is None else np.asarray(mask, bool)
    inside = np.flatnonzero(sel)  # (indices: a boolean index, or np.compress of a strided view, is slower)
    pol = polar_angles_deg(np.asarray(points)[inside])  # the points in the mask only
    ring_of = np.asarray(rings)[inside]
    best, best_d = -1, np.inf
    for k in np.unique(ring_of):
        d = abs(float(np.median(pol[ring_of == k])) - centre_deg)
        if d < best_d:
            best, best_d = int(k), d
    if best < 0:
        raise ValueError("no points in the band: the scan has no returns")
    return best


def scan_from_ring(
    ring_points_level: np.ndarray,
    origin_level: np.ndarray,
    angle_min_rad: float,
    angle_increment_rad: float,
    count: int,
    max_gap_rad: float = np.radians(0.3),
    max_jump: float = 0.1,
    height_m: float = float("nan"),
) -> LaserScan:
    """One ring, in its stored (azimuth) order, as a polyline cast exactly at every bin's bearing.

    Consecutive points are joined unless their bearings (around the origin) are more than
    ``max_gap_rad`` apart (a missing return) or their ranges differ by more than ``max_jump``
    of the nearer (an occlusion edge). Casting the joined segments, rather than binning points,
    removes the bin quantisation: on a facade seen at a grazing angle a point 0.1 deg off a bin's
    centre is 10 cm off in range at 20 m.
    """
    P = np.asarray(ring_points_level, dtype=np.float64)
    o = np.asarray(origin_level, dtype=np.float64)
    xy = P[:, :2] - o[:2]
    r = np.hypot(xy[:, 0], xy[:, 1])
    a = np.arctan2(xy[:, 1], xy[:, 0])
    gap = np.abs((np.diff(a) + np.pi) % (2 * np.pi) - np.pi)
    jump = np.abs(np.diff(r)) / np.maximum(np.minimum(r[:-1], r[1:]), 1e-6)
    join = (gap <= max_gap_rad) & (jump <= max_jump)
    segs = np.stack([P[:-1, :2][join], P[1:, :2][join]], axis=1)
    ranges = scan_from_segments(segs, o[:2], angle_min_rad, angle_increment_rad, count)
    full = count * angle_increment_rad >= 2 * np.pi - 1e-9
    return LaserScan(angle_min_rad, angle_increment_rad, ranges, o.copy(), height_m, bool(full))

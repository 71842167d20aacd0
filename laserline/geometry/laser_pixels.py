"""The input laser's own pixels: where a scan's returns fall in the image.

A record's ground truth holds the laser's own measurements wherever its points land in the
image (KITTI's projected sweep contains the chosen ring; NYU's depth holds the plane's line the
simulated laser was cut from). There the reference equals the truth by construction, so a score
with them measures the input as much as the model. ``scan_pixel_mask`` draws the scan as a curve
in 3D and marks the pixels it crosses:

- the returns (raw ranges, NaN = none) are joined beam to beam, as ``velodyne.scan_from_ring``
  joins a ring, unless a neighbour has no return or the ranges jump by more than ``max_jump``;
- a point at horizontal range r from the laser's origin O lies at height O_z + r tan(elevation):
  elevation 0 for a planar laser (NYU's simulated one, robot lidars), the band's elevation for a
  Velodyne ring (90 deg minus its polar angle);
- each joined chord is sampled every quarter pixel or finer; a sample marks the pixel of its
  rounded (u, v), the rounding of ``velodyne.project_to_depth``.

For a planar laser this is exact up to the pixel grid. A real Velodyne ring is no cone: on the
KITTI fixture frame the chosen ring's polar angles spread over 87.5..88.5 deg (+-6 px at 20 m),
so prep-kitti stores the ring's exact pixels (the ``laser_pixels`` column) and this curve is the
fallback for records without it.
"""

from __future__ import annotations

import numpy as np

from .camera import PinholeCamera
from .scan import LaserScan

__all__ = ["scan_pixel_mask"]


def scan_pixel_mask(
    scan: LaserScan, camera: PinholeCamera, R_level_cam: np.ndarray, elevation_rad: float = 0.0, max_jump: float = 0.1
) -> np.ndarray:
    """(H, W) bool: the pixels the scan's joined returns cross (see the module doc).

    scan: raw scan (ranges (B,) metres, NaN = no return) in the level frame of the camera whose
    rotation is R_level_cam (3, 3; p_level = R p_cam). elevation_rad: the beams' angle above the
    horizontal plane. max_jump: neighbours whose ranges differ by more than this share of the
    nearer one are not joined (an occlusion edge)."""
    r = np.asarray(scan.ranges_m, dtype=np.float64)
    R = np.asarray(R_level_cam, dtype=np.float64)
    if R.shape != (3, 3):
        raise ValueError(f"R_level_cam must be (3, 3), got {R.shape}")
    mask = np.zeros((camera.height, camera.width), bool)
    ok = np.isfinite(r) & (r > 0)
    if not ok.any():
        return mask
    a = scan.angles_rad
    o = np.asarray(scan.origin_level, dtype=np.float64)
    P = np.stack([o[0] + r * np.cos(a), o[1] + r * np.sin(a), o[2] + r * np.tan(elevation_rad)], axis=-1)
    nxt = np.arange(len(r)) + 1
    if scan.full_circle:
        nxt %= len(r)
    else:
        nxt = nxt[:-1]
    first = np.arange(len(nxt))
    with np.errstate(invalid="ignore"):
        jump = np.abs(r[first] - r[nxt]) / np.minimum(r[first], r[nxt])
    join = ok[first] & ok[nxt] & (jump <= max_jump)
    A, B = P[first[join]], P[nxt[join]]
    # only chords in front of the camera (both ends 1 cm or more ahead) are drawn
    front_ab = ((A @ R)[:, 2] > 0.01) & ((B @ R)[:, 2] > 0.01)
    A, B = A[front_ab], B[front_ab]
    points = [P[ok]]
    if len(A):
        # samples per chord: a quarter pixel at the chord's nearer end (its projected length bound)
        near_z = np.minimum((A @ R)[:, 2], (B @ R)[:, 2])  # level -> camera: p_cam = R^T p_level
        length_px = np.linalg.norm(B - A, axis=1) * max(camera.fx, camera.fy) / near_z
        steps = np.clip(np.ceil(4 * length_px), 1, 4 * max(camera.width, camera.height)).astype(np.int64)
        chord = np.repeat(np.arange(len(A)), steps)
        t = (np.arange(steps.sum()) - np.repeat(np.cumsum(steps) - steps, steps)) / np.repeat(steps, steps)
        points.append(A[chord] + t[:, None] * (B[chord] - A[chord]))
    cam = np.concatenate(points) @ R
    front = cam[:, 2] > 0
    uv, _ = camera.project(cam[front])
    u, v = np.round(uv[:, 0]).astype(np.int64), np.round(uv[:, 1]).astype(np.int64)
    inside = (u >= 0) & (u < camera.width) & (v >= 0) & (v < camera.height)
    mask[v[inside], u[inside]] = True
    return mask

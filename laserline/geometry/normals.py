"""Surface normals from a depth map with square support (Gupta et al., CVPR 2013).

A port of rgbdutils' computeNormalsSquareSupport: for every pixel a plane n . p = 1 is fitted
by least squares to the back-projected points of the (2r+1) x (2r+1) window around it, with
missing pixels left out and box-filtered sums (zero padding at the border, as MATLAB's
filter2). Normals are oriented away from the camera (n . p >= 0).
"""

from __future__ import annotations

import cv2
import numpy as np

from .camera import PinholeCamera

__all__ = ["gupta_normals"]


def _box_sum(plane: np.ndarray, radius: int) -> np.ndarray:
    """Sum over a (2r+1)^2 window, zero outside the image (MATLAB filter2 'same' with ones)."""
    k = 2 * radius + 1
    return cv2.boxFilter(plane, ddepth=-1, ksize=(k, k), normalize=False, borderType=cv2.BORDER_CONSTANT)


def gupta_normals(
    depth_m: np.ndarray,
    missing: np.ndarray | None,
    camera: PinholeCamera,
    radius: int = 10,
) -> np.ndarray:
    """Per-pixel unit normals, (H, W, 3) in the camera frame, NaN where no plane can be fitted.

    depth_m: (H, W) metres (NYU's filled ``depths``); 0 or non-finite counts as missing.
    missing: (H, W) bool, pixels to leave out of the fits (NYU: ``rawDepths == 0``), or None.
    radius: half-width r of the square window; Gupta uses 10 for gravity, 3 for features.
    """
    depth = np.asarray(depth_m, dtype=np.float64)
    if depth.shape != (camera.height, camera.width):
        raise ValueError(f"depth_m must be ({camera.height}, {camera.width}), got {depth.shape}")
    if missing is not None and np.shape(missing) != depth.shape:
        raise ValueError(f"missing must have the depth's shape {depth.shape}, got {np.shape(missing)}")
    if radius < 1:
        raise ValueError(f"radius must be >= 1, got {radius}")

    u = (np.arange(camera.width, dtype=np.float64) - camera.cx) / camera.fx
    v = (np.arange(camera.height, dtype=np.float64) - camera.cy) / camera.fy
    ray_x = np.broadcast_to(u[None, :], depth.shape)
    ray_y = np.broadcast_to(v[:, None], depth.shape)
    bad = ~np.isfinite(depth) | (depth <= 0)
    if missing is not None:
        bad |= np.asarray(missing, dtype=bool)

    # Plane n . p = 1 divided by z: n . (x/z, y/z, 1) = 1/z, with x/z, y/z the pixel's ray.
    keep = (~bad).astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_z = np.where(bad, 0.0, 1.0 / depth)
    a = ray_x * keep
    b = ray_y * keep
    m11, m12, m13, m22, m23, m33, r1, r2, r3 = (
        _box_sum(np.ascontiguousarray(x), radius)
        for x in (a * a, a * b, a, b * b, b, keep, a * inv_z, b * inv_z, inv_z)
    )

    # Adjugate of the symmetric 3x3 normal matrix (its determinant >= 0 drops out on normalising).
    c11 = m22 * m33 - m23 * m23
    c12 = -(m12 * m33 - m13 * m23)
    c13 = m12 * m23 - m13 * m22
    c22 = m11 * m33 - m13 * m13
    c23 = -(m11 * m23 - m12 * m13)
    c33 = m11 * m22 - m12 * m12
    nx = c11 * r1 + c12 * r2 + c13 * r3
    ny = c12 * r1 + c22 * r2 + c23 * r3
    nz = c13 * r1 + c23 * r2 + c33 * r3
    with np.errstate(divide="ignore", invalid="ignore"):
        # Orient: first z >= 0, then away from the camera (n . p >= 0 for the unmasked point p,
        # Gupta's Xf), with sign 0 or NaN counted as +1.
        scale = 1.0 / np.sqrt(nx * nx + ny * ny + nz * nz)
        scale = np.where(nz < 0, -scale, scale)
        nx, ny, nz = nx * scale, ny * scale, nz * scale
        facing = (nx * ray_x + ny * ray_y + nz) * depth
    flip = facing < 0
    sign = np.where(flip, -1.0, 1.0)
    return np.stack([nx * sign, ny * sign, nz * sign], axis=-1)

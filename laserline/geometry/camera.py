"""Pinhole camera model in the OpenCV convention.

Camera frame: x right, y down, z forward; depth is the z coordinate. Pixel centres sit at
integer (u, v), 0-based. (MATLAB code uses a 1-based grid: subtract 1 from its cx, cy.)
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

__all__ = ["PinholeCamera", "NYU_COLOR_CAMERA", "Size", "resize_image", "resize_depth"]


@dataclass(frozen=True, order=True)
class Size:
    """An image size in pixels; ``str(size)`` is its name "WxH", which also names its record columns."""

    width: int
    height: int

    MIN_SIDE = 8
    MAX_SIDE = 16384

    def __post_init__(self) -> None:
        if int(self.width) != self.width or int(self.height) != self.height:
            raise ValueError(f"size {self.width}x{self.height}: width and height must be whole pixels")
        if self.width < self.MIN_SIDE or self.height < self.MIN_SIDE:
            raise ValueError(f"size {self.width}x{self.height} is too small (each side >= {self.MIN_SIDE})")
        if self.width > self.MAX_SIDE or self.height > self.MAX_SIDE:
            raise ValueError(f"size {self.width}x{self.height} is too large (each side <= {self.MAX_SIDE})")

    def __str__(self) -> str:
        return f"{self.width}x{self.height}"

    @property
    def suffix(self) -> str:
        """The column-name suffix of this size's copies: "_WxH"."""
        return f"_{self}"

    @classmethod
    def parse(cls, text: str) -> Size:
        """ "320x256" -> Size(320, 256); ValueError naming the text otherwise."""
        m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", str(text))
        if m is None:
            raise ValueError(f"{text!r} is not WIDTHxHEIGHT (e.g. 320x256)")
        return cls(int(m.group(1)), int(m.group(2)))


@dataclass(frozen=True)
class PinholeCamera:
    """Intrinsics of an undistorted pinhole camera; focal lengths and centre in pixels."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @classmethod
    def from_matrix(cls, K: np.ndarray, width: int, height: int) -> PinholeCamera:
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3):
            raise ValueError(f"K must be (3, 3), got {K.shape}")
        return cls(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), int(width), int(height))

    @property
    def K(self) -> np.ndarray:
        """(3, 3) intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def as_float32(self) -> PinholeCamera:
        """This camera with fx, fy, cx, cy rounded to float32, as the records store its K: the
        camera a reader of the records rebuilds, bit for bit."""
        return PinholeCamera(
            *(float(np.float32(v)) for v in (self.fx, self.fy, self.cx, self.cy)), self.width, self.height
        )

    @property
    def size(self) -> Size:
        return Size(self.width, self.height)

    def normalized_coordinates(self) -> tuple[np.ndarray, np.ndarray]:
        """((W,) x = (u - cx) / fx, (H,) y = (v - cy) / fy): the ray (x, y, 1) of pixel (u, v).

        The one definition of a pixel's ray; ``pixel_rays`` and every renderer build on it."""
        x = (np.arange(self.width, dtype=np.float64) - self.cx) / self.fx
        y = (np.arange(self.height, dtype=np.float64) - self.cy) / self.fy
        return x, y

    def pixel_rays(self) -> np.ndarray:
        """(H, W, 3) ray of each pixel centre with z = 1 (so a point at depth d is d * ray).

        Cached per camera and read-only: copy before changing it."""
        return _pixel_rays(self)

    def back_project(self, depth_m: np.ndarray) -> np.ndarray:
        """depth (H, W) metres, 0 or NaN = missing -> points (H, W, 3) metres, camera frame."""
        depth_m = np.asarray(depth_m, dtype=np.float64)
        if depth_m.shape != (self.height, self.width):
            raise ValueError(f"depth must be ({self.height}, {self.width}), got {depth_m.shape}")
        return self.pixel_rays() * depth_m[..., None]

    def project(self, points_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """points (..., 3) camera frame -> (uv (..., 2) pixels, z (...) metres)."""
        p = np.asarray(points_cam, dtype=np.float64)
        z = p[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.fx * p[..., 0] / z + self.cx
            v = self.fy * p[..., 1] / z + self.cy
        return np.stack([u, v], axis=-1), z

    def crop(self, left: int, top: int, width: int, height: int) -> PinholeCamera:
        """The camera of the sub-image whose top-left pixel is (left, top)."""
        return PinholeCamera(self.fx, self.fy, self.cx - left, self.cy - top, int(width), int(height))

    def resize(self, width: int | Size, height: int | None = None) -> PinholeCamera:
        """The camera of the whole image resampled to width x height, or to a Size (pixel-centre convention)."""
        if isinstance(width, Size):
            width, height = width.width, width.height
        sx, sy = width / self.width, height / self.height
        return PinholeCamera(
            self.fx * sx, self.fy * sy, (self.cx + 0.5) * sx - 0.5, (self.cy + 0.5) * sy - 0.5, int(width), int(height)
        )


@lru_cache(maxsize=16)
def _pixel_rays(camera: PinholeCamera) -> np.ndarray:
    u, v = camera.normalized_coordinates()
    rays = np.empty((camera.height, camera.width, 3))
    rays[..., 0] = u[None, :]
    rays[..., 1] = v[:, None]
    rays[..., 2] = 1.0
    rays.flags.writeable = False
    return rays


def resize_image(rgb: np.ndarray, size: Size) -> np.ndarray:
    """Area-averaged resize of an (H, W, 3) uint8 image to ``size`` (the camera: ``camera.resize(size)``)."""
    return cv2.resize(np.ascontiguousarray(rgb), (size.width, size.height), interpolation=cv2.INTER_AREA)


def resize_depth(depth_m: np.ndarray, size: Size) -> np.ndarray:
    """Nearest-neighbour resize of an (H, W) depth map (float32), so 0 (missing) never blends into valid depth."""
    return cv2.resize(np.asarray(depth_m, np.float32), (size.width, size.height), interpolation=cv2.INTER_NEAREST)


# NYU Depth V2 colour camera (toolbox camera_params.m, 1-based cx, cy converted to 0-based).
NYU_COLOR_CAMERA = PinholeCamera(
    fx=5.1885790117450188e02,
    fy=5.1946961112127485e02,
    cx=3.2558244941119034e02 - 1.0,
    cy=2.5373616633400465e02 - 1.0,
    width=640,
    height=480,
)

"""What every reader returns: a ``Frame``; what every dataset is: a ``FrameSource``.

A frame is one camera image with what the source knows about it, in the camera frame and in
metres: the depth the dataset gives as ground truth, the sensor's own measured depth, the
camera, a gravity prior where the source has one (an accelerometer, a fixed mount), and a real
laser's points with ``T_cam_laser`` where the source has a real laser (KITTI's Velodyne, a
robot's LaserScan). Nothing here does geometry; each source's sample maker does.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Protocol, TypeVar, runtime_checkable

import cv2
import numpy as np

from ..geometry.camera import PinholeCamera
from ..quality import Flag
from .columns import ColumnSet

C = TypeVar("C", bound=ColumnSet)

__all__ = ["Frame", "FrameSource", "clean_depth", "rgb_from_bgr", "capped_frame"]


def clean_depth(depth_m: np.ndarray) -> tuple[np.ndarray, int]:
    """(depth as float32 with NaN, +-inf and negative values set to 0 = missing, how many were).

    Every reader passes its depth through here: stored depth is 0 where missing, never NaN."""
    d = np.asarray(depth_m, dtype=np.float32)
    bad = ~np.isfinite(d) | (d < 0)
    count = int(bad.sum())
    if count:
        d = np.where(bad, np.float32(0), d)
    return d, count


_CV_COLOUR_TYPES = {np.dtype(np.uint8), np.dtype(np.uint16), np.dtype(np.float32)}  # what cv2.cvtColor takes


def rgb_from_bgr(bgr: np.ndarray) -> np.ndarray:
    """(H, W, 3) RGB of an (H, W, 3) BGR or (H, W, 4) BGRA image (OpenCV's order), in new memory:
    the same values as ``bgr[..., 2::-1]`` copied, by OpenCV's channel swap (a reversed last axis
    copied by numpy is a strided loop, 2.7 ms against 0.04 at 1242x375)."""
    if bgr.ndim != 3 or bgr.shape[2] not in (3, 4):
        raise ValueError(f"expected an (H, W, 3) or (H, W, 4) image, got shape {bgr.shape}")
    if bgr.size == 0 or bgr.dtype not in _CV_COLOUR_TYPES:  # what OpenCV's swap does not take
        return np.ascontiguousarray(bgr[..., 2::-1])
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB if bgr.shape[2] == 3 else cv2.COLOR_BGRA2RGB)


@dataclass(frozen=True)
class Frame:
    """One frame of a dataset (see the module doc).

    frame_id: the dataset's own name of the frame (NYU "00001", KITTI "<date>/<drive>/<file>",
    NYU raw "<scene>/<depth file>"); it also seeds the simulated laser's noise.
    rgb: (H, W, 3) uint8. depth_m: (H, W) float32 metres, 0 = missing: the ground truth (NYU's
    filled ``depths``, the registered raw depth, KITTI's projected sweep or benchmark map).
    raw_depth_m: (H, W) float32 metres, 0 = missing: what the depth sensor measured (NYU
    ``rawDepths``; the same array as depth_m where the source fills nothing).
    camera: the pinhole camera of rgb and both depth maps (undistorted).
    gravity_prior_cam: (3,) unit gravity in the camera frame from outside the image (NYU raw's
    accelerometer, KITTI's Velodyne mount or OXTS), or None; gravity_prior_rule names it.
    laser_points: (N, 3) metres in the laser's own frame, and T_cam_laser (4, 4) laser -> camera,
    where the source has a real laser; else None. A 2D laser's points are its beams in scan
    order, NaN rows where a beam has no return (a robot's LaserScan, deskewed to time_s); a
    full-circle scan repeats its first beam at the end, closing the ring.
    camera_height_m: the camera centre above the floor where the source knows it (a robot's
    TF), else NaN (found from the depth, or from the laser's mount).
    column_sets: the columns only some sources have (core.columns.ColumnSet: NYU raw's
    synchronisation, a bag's offsets and gravity priors); ``column_set(kind)`` finds one.
    flags: quality flags the reader raised (the depth cleaning, synchronisation offsets).
    """

    frame_id: str
    scene: str
    rgb: np.ndarray
    depth_m: np.ndarray
    raw_depth_m: np.ndarray
    camera: PinholeCamera
    time_s: float = math.nan
    gravity_prior_cam: np.ndarray | None = None
    gravity_prior_rule: str = ""
    laser_points: np.ndarray | None = None
    T_cam_laser: np.ndarray | None = None
    column_sets: tuple[ColumnSet, ...] = ()
    flags: tuple[Flag, ...] = ()
    camera_height_m: float = math.nan

    def __post_init__(self) -> None:
        shape = (self.camera.height, self.camera.width)
        if self.rgb.shape != shape + (3,) or self.rgb.dtype != np.uint8:
            raise ValueError(
                f"frame {self.frame_id}: rgb must be {shape + (3,)} uint8, got {self.rgb.shape} {self.rgb.dtype}"
            )
        for name in ("depth_m", "raw_depth_m"):
            d = getattr(self, name)
            if d.shape != shape or d.dtype != np.float32:
                raise ValueError(f"frame {self.frame_id}: {name} must be {shape} float32, got {d.shape} {d.dtype}")
        if (self.laser_points is None) != (self.T_cam_laser is None):
            raise ValueError(f"frame {self.frame_id}: laser_points and T_cam_laser come together")

    def column_set(self, kind: type[C]) -> C | None:
        """The frame's column set of that kind (core.columns.ColumnSet), or None."""
        return next((c for c in self.column_sets if isinstance(c, kind)), None)

    @property
    def valid(self) -> np.ndarray:
        """(H, W) bool: where the depth sensor measured (raw depth > 0)."""
        return self.raw_depth_m > 0


@runtime_checkable
class FrameSource(Protocol):
    """A dataset as the prep job sees it: ``len()`` frames, addressed 0..N-1.

    ``frame(i)`` reads frame i; it raises ``errors.FrameError`` for a frame to skip (a bad file
    of one frame, listed in the manifest) and ``errors.InputFileError`` for a fault that stops
    the job (the dataset file itself is bad). ``subset(indices)`` is a source of those frames
    only, cheap to send to a worker process (paths, not pixels)."""

    def __len__(self) -> int: ...

    def frame_id(self, i: int) -> str: ...

    def frame(self, i: int) -> Frame: ...

    def subset(self, indices: Sequence[int]) -> FrameSource: ...


def capped_frame(frame: Frame, cap_m: float) -> Frame:
    """The frame as the records store it: both depth maps capped at ``cap_m`` metres (float32),
    the camera's K rounded to float32 (PinholeCamera.as_float32)."""
    cap = np.float32(cap_m)
    depth = np.minimum(frame.depth_m, cap)
    same = frame.raw_depth_m is frame.depth_m  # a bag's: one map, stored (and compressed) once for both columns
    return replace(
        frame,
        depth_m=depth,
        raw_depth_m=depth if same else np.minimum(frame.raw_depth_m, cap),
        camera=frame.camera.as_float32(),
    )

"""Which ground-truth pixels are the input laser's own (``evaluate --exclude-input-pixels``).

Rule, per record row:

- records that store ``laser_pixels`` (prep-kitti): those pixels, the input laser's own points
  (the chosen ring, or the whole band for the nearest/median collapses) projected exactly as
  the ground truth's sweep is (rounded pixel, ``velodyne.project_to_depth``);
- otherwise the scan's joined returns drawn as a curve in the image
  (``geometry.laser_pixels.scan_pixel_mask``): on the laser's plane (elevation 0; NYU's
  simulated laser, robot lidars), or for KITTI records made before the column existed at the
  band's elevation (90 deg minus ``params.polar_deg``), an approximation: a real ring is no cone.

A row whose laser has no return (``laser_valid`` 0) has no input pixel.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ..geometry.camera import PinholeCamera
from ..geometry.gravity import R_level_cam_from_gravity
from ..geometry.laser_pixels import scan_pixel_mask
from ..records.manifest import Manifest
from ..records.schema import scan_from_columns
from ..sources.registry import by_dataset

__all__ = ["INPUT_PIXEL_KEYS", "input_pixel_keys", "input_laser_pixels", "input_pixel_rule"]

INPUT_PIXEL_KEYS = (
    "scan_ranges",
    "scan_angle_min_rad",
    "scan_angle_increment_rad",
    "scan_full_circle",
    "laser_origin_level",
    "laser_height_m",
    "laser_valid",
    "intrinsics",
    "gravity_cam",
)


def input_pixel_keys(available: list[str]) -> list[str]:
    """The columns ``input_laser_pixels`` reads, of those a record set has."""
    if "laser_pixels" in available:
        return ["laser_pixels"]
    return [k for k in INPUT_PIXEL_KEYS if k in available]


def _elevation_rad(manifest: Manifest) -> float:
    if by_dataset(manifest.dataset).name == "kitti":  # its band's centre elevation
        return float(np.radians(90.0 - float((manifest.params or {}).get("polar_deg", 88.0))))
    return 0.0


def input_pixel_rule(manifest: Manifest, available: list[str]) -> str:
    """One line saying which rule ``input_laser_pixels`` follows for these records."""
    if "laser_pixels" in available:
        return "stored by prep: the input laser's own points projected as the ground truth is"
    el = np.degrees(_elevation_rad(manifest))
    if el:
        return (
            f"the scan's returns drawn at the band's elevation {el:g} deg "
            f"(approximate: re-run prep-kitti for the exact pixels)"
        )
    return "the scan's returns drawn on the laser's plane"


def input_laser_pixels(row: Mapping[str, Any], shape: tuple[int, int], manifest: Manifest) -> np.ndarray:
    """(H, W) bool: the input laser's own pixels of one record row (see the module doc); shape
    is the ground truth's (H, W) at full resolution."""
    if "laser_pixels" in row:
        mask = np.asarray(row["laser_pixels"]).astype(bool)
        if mask.shape != tuple(shape):
            raise ValueError(f"laser_pixels is {mask.shape}, the ground truth {tuple(shape)}")
        return mask
    if "laser_valid" in row and not int(row["laser_valid"]):
        return np.zeros(shape, bool)
    camera = PinholeCamera.from_matrix(np.asarray(row["intrinsics"], np.float64), shape[1], shape[0])
    R = R_level_cam_from_gravity(np.asarray(row["gravity_cam"], np.float64))
    return scan_pixel_mask(scan_from_columns(row), camera, R, _elevation_rad(manifest))

"""Analytic scenes for geometry tests: depth maps of planes seen by a posed camera."""

from __future__ import annotations

import numpy as np

from laserline.geometry.camera import PinholeCamera


def rotation(pitch_deg: float, roll_deg: float) -> np.ndarray:
    """R_world_cam for a camera at yaw 0 looking along world +x (world z up), pitched and rolled."""
    p, r = np.radians(pitch_deg), np.radians(roll_deg)
    level = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # cam x,y,z in world columns
    Rx = np.array([[1, 0, 0], [0, np.cos(p), -np.sin(p)], [0, np.sin(p), np.cos(p)]])
    Rz = np.array([[np.cos(r), -np.sin(r), 0], [np.sin(r), np.cos(r), 0], [0, 0, 1]])
    return level @ Rx @ Rz


def box_room_depth(camera: PinholeCamera, R_world_cam: np.ndarray, position: np.ndarray, size) -> np.ndarray:
    """Exact camera-z depth of the inside of an axis-aligned box room [0, X] x [0, Y] x [0, Z]."""
    rays = camera.pixel_rays() @ R_world_cam.T
    best = np.full(rays.shape[:2], np.inf)
    for axis in range(3):
        for wall in (0.0, size[axis]):
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (wall - position[axis]) / rays[..., axis]
            t = np.where(t > 0, t, np.inf)
            best = np.minimum(best, t)
    return best  # rays have camera z = 1, so t is depth

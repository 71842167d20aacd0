"""prep-kitti's sample maker: a KITTI frame (its image, projected ground truth and Velodyne sweep)
-> Sample. Gravity from the Velodyne's -z (fixed mount; or the frame's OXTS roll and pitch, read by
the reader), the level frame of camera 2, the 2D scan from the Velodyne points at polar angle
88 +- 2 deg collapsed to one range per bearing (one recovered ring by default, or the band's
nearest / median), kept with the Velodyne's true origin (0.27 m behind camera 2), median filter +
interpolation and the exact reference depth; the input laser's own pixels beside it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...core.beams import BeamGrid
from ...core.frame import Frame, capped_frame
from ...core.quality import Quality
from ...core.sample import LaserPart, Sample
from ...core.timings import Timings
from ...errors import FrameError
from ...geometry.camera import Size
from ...geometry.gravity import R_level_cam_from_gravity, T_level_sensor
from ...geometry.reference import ReferenceSpec
from ...geometry.scan import full_circle_bearings, scan_from_points
from ...geometry.velodyne import band_mask, project_to_depth, recover_rings, ring_nearest_polar, scan_from_ring
from ...quality import SkipReason
from ...records.schema import LaserPixelColumns
from .quality import KittiFloorRule

__all__ = ["KittiSampleMaker"]


@dataclass(frozen=True)
class BandFacts:
    """A KITTI sample's quality details: how the Velodyne's band was collapsed, the ring taken
    (ring collapse), and the band's point count."""

    collapse: str
    ring: int
    band_points: int


@dataclass(frozen=True)
class KittiSampleMaker:
    """Frame (with the Velodyne sweep as its laser) -> Sample: the band at ``polar_deg`` +-
    ``polar_halfwidth_deg`` collapsed to one range per bearing bin (one recovered ring, or the
    band's nearest / median), placed in the level frame at the Velodyne's true origin, then
    filtered and rendered by ``spec``. Depth is capped at the spec's max_depth_m; the camera's
    height is the Velodyne's mounting height plus the camera's height above it."""

    spec: ReferenceSpec
    polar_deg: float = 88.0
    polar_halfwidth_deg: float = 2.0
    collapse: str = "ring"
    resolution_deg: float = 0.2
    velodyne_height_m: float = 1.73
    sizes: tuple[Size, ...] = ()

    def beam_grid(self) -> BeamGrid:
        return BeamGrid(*full_circle_bearings(self.resolution_deg), True)

    def __call__(self, frame: Frame, timings: Timings) -> Sample:
        fid = frame.frame_id
        with timings.stage("scan"):
            gravity = np.asarray(frame.gravity_prior_cam, np.float32)
            R = R_level_cam_from_gravity(gravity.astype(np.float64))
            T_level_velo = T_level_sensor(R, frame.T_cam_laser)
            pts = frame.laser_points
            band = band_mask(pts, self.polar_deg, self.polar_halfwidth_deg) if len(pts) else np.zeros(0, bool)
            if not band.any():
                raise FrameError(
                    fid,
                    SkipReason.NO_SCAN_RETURNS,
                    f"no Velodyne point at polar angle {self.polar_deg} +- {self.polar_halfwidth_deg} deg",
                )
            a0, inc, count = full_circle_bearings(self.resolution_deg)
            origin = T_level_velo[:3, 3]
            ring = -1
            if self.collapse == "ring":
                rings = recover_rings(pts)
                ring = ring_nearest_polar(pts, rings, self.polar_deg, band)
                chosen = band & (rings == ring)  # the window keeps the ring's stray points out
            else:
                chosen = band
            # (by index: a boolean index, or np.compress of the reader's strided view, is slower)
            chosen_pts = pts[np.flatnonzero(chosen)]
            chosen_level = chosen_pts @ T_level_velo[:3, :3].T + origin
            if self.collapse == "ring":
                scan = scan_from_ring(chosen_level, origin, a0, inc, count, height_m=self.velodyne_height_m)
            else:
                scan = scan_from_points(chosen_level, origin, a0, inc, count, self.collapse, self.velodyne_height_m)
            # the input laser's own pixels, projected as the ground truth is (evaluate --exclude-input-pixels)
            cam = frame.camera
            P_image_velo = cam.K @ np.asarray(frame.T_cam_laser, np.float64)[:3]
            laser_pixels = project_to_depth(chosen_pts, P_image_velo, cam.width, cam.height) > 0
        with timings.stage("render"):
            maps = self.spec.make_or_skip(fid, scan, frame.camera, R, self.sizes)
        quality = Quality(
            frame.gravity_prior_rule,
            str(KittiFloorRule.VELODYNE_MOUNT),
            tuple(str(f) for f in frame.flags),
            details=BandFacts(self.collapse, int(ring), int(band.sum())),
        )
        laser = LaserPart(self.velodyne_height_m, maps.scan.origin_level.astype(np.float32), count, maps)
        return Sample(
            capped_frame(frame, self.spec.max_depth_m),
            gravity,
            self.velodyne_height_m - float(T_level_velo[2, 3]),
            quality,
            (laser,),
            (LaserPixelColumns(laser_pixels.astype(np.uint8)),),
        )

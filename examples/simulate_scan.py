"""Simulate a 2D laser at any height from one NYU frame and render its reference depth.

    python examples/simulate_scan.py /data/nyu_depth_v2_labeled.mat 0 0.5 rplidar-a2

Prints the gravity estimate, the floor, and how many beams returned; writes reference.png.
"""

import sys

import cv2
import numpy as np

from laserline.geometry.frame_geometry import frame_geometry
from laserline.geometry.reference import ReferenceSpec
from laserline.geometry.scan import SENSOR_PRESETS
from laserline.sources.nyu.reader import NyuLabeled
from laserline.viz.previews import colorize_depth


def main(mat: str, index: str = "0", height_m: str = "0.8", sensor: str = "paper") -> None:
    frame = NyuLabeled(mat).frame(int(index))
    geom = frame_geometry(frame.depth_m, frame.raw_depth_m, frame.camera)
    print(
        f"gravity_cam {np.round(geom.gravity.gravity_cam, 4)} ({geom.gravity.rule}), "
        f"camera {geom.floor.camera_height_m:.3f} m above the floor ({geom.floor.rule}), flags {geom.flags}"
    )
    spec = ReferenceSpec(SENSOR_PRESETS[sensor])  # the paper's filter and depth limits; noise seeded by frame id
    laser = spec.simulate_lasers(
        frame.depth_m,
        frame.camera,
        geom.gravity.gravity_cam,
        geom.floor.camera_height_m,
        frame.frame_id,
        (float(height_m),),
    )[0]
    if laser is None:
        sys.exit(f"the laser plane at {float(height_m):.2f} m meets nothing in frame {frame.frame_id}")
    print(f"{laser.scan.valid_count}/{len(laser.scan.ranges_m)} beams returned at {float(height_m):.2f} m")
    if not cv2.imwrite("reference.png", colorize_depth(laser.full, 10.0)[..., ::-1]):
        sys.exit("could not write reference.png")


if __name__ == "__main__":
    main(*sys.argv[1:5])

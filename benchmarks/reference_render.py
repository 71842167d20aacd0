"""The closed-form reference renderer against an independent open3d ray cast, in one run.

    python benchmarks/reference_render.py --frames 20 --seed 0

For synthetic NYU frames, the pipeline's own filtered scans are extruded into vertical quads
(open3d RaycastingScene) and cast pixel by pixel; the closed form must agree to 1 mm on every
pixel and be faster. Prints max |difference| and the time ratio (ray cast / closed form).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from laserline.geometry.frame_geometry import frame_geometry
from laserline.geometry.gravity import R_level_cam_from_gravity
from laserline.geometry.reference import ReferenceSpec, render_reference_depth
from laserline.geometry.reference_check import extruded_scan_mesh
from laserline.geometry.scan import SENSOR_PRESETS
from laserline.sources.nyu.reader import NyuLabeled
from laserline.synth.nyu import synth_nyu
from laserline.synth.raycast import MeshScene


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        synth_nyu(tmp, frames=args.frames, seed=args.seed)
        reader = NyuLabeled(Path(tmp) / "nyu_depth_v2_labeled.mat")
        t_closed = t_cast = t_build = 0.0
        worst, pixels, frames = 0.0, 0, 0
        for i in range(len(reader)):
            f = reader.frame(i)
            geom = frame_geometry(f.depth_m, f.raw_depth_m, f.camera)
            ls = ReferenceSpec(SENSOR_PRESETS["paper"]).simulate_lasers(
                f.depth_m, f.camera, geom.gravity.gravity_cam, geom.floor.camera_height_m, f.frame_id, (0.8,)
            )[0]
            if ls is None:
                continue
            scan, R = ls.scan_filtered, R_level_cam_from_gravity(np.float32(geom.gravity.gravity_cam))
            t0 = time.perf_counter()
            for _ in range(args.repeat):
                closed = render_reference_depth(scan, f.camera, R, 0.1, 10.0)
            t1 = time.perf_counter()
            build = 0.0
            for _ in range(args.repeat):
                tb = time.perf_counter()
                scene = MeshScene([extruded_scan_mesh(scan)])
                build += time.perf_counter() - tb
                rays = f.camera.pixel_rays() @ R.T
                t = scene.cast(np.zeros(3), rays)["t_hit"]
                cast = np.clip(np.where(np.isfinite(t), t, 10.0), 0.1, 10.0)
            t2 = time.perf_counter()
            t_closed += t1 - t0
            t_cast += t2 - t1
            t_build += build
            worst = max(worst, float(np.max(np.abs(closed - cast))))
            pixels += closed.size
            frames += 1
    print(f"{frames} frames, {pixels} pixels at 640x480")
    print(f"max |closed form - ray cast| = {1000 * worst:.4f} mm over all pixels")
    per = frames * args.repeat
    print(
        f"closed form {1000 * t_closed / per:.1f} ms/frame; "
        f"open3d ray cast {1000 * t_cast / per:.1f} ms/frame with its "
        f"scene build ({1000 * t_build / per:.1f} ms), {1000 * (t_cast - t_build) / per:.1f} ms without"
    )
    print(
        f"ratio ray cast / closed form: {t_cast / t_closed:.1f}x (build included), "
        f"{(t_cast - t_build) / t_closed:.1f}x (cast only)"
    )


if __name__ == "__main__":
    main()

"""prep-kitti against the exact truth of synthetic streets (HDL-64E model, real camera offset).

    python benchmarks/accuracy_kitti.py --frames 50 --seed 0

Prints (1) the collapsed scan against the true horizontal scan at the band's elevation (share
of bins within 5 cm), for each collapse rule, with "nearest" over the whole band as the
baseline; (2) the reference depth against an independent open3d ray cast of the extruded scan
from camera 2, the Velodyne 0.27 m behind it (max |difference|); (3) the projected sweep
against the true depth of image_02 (share within 5 cm; the Velodyne sees past edges the
camera cannot, 0.27 m away).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import h5py
import numpy as np

from laserline.geometry.gravity import R_level_cam_from_gravity
from laserline.geometry.reference_check import chord_cast_depth, extruded_scan_mesh
from laserline.sources.kitti.prep import KittiPrepOptions, kitti_sample
from laserline.sources.kitti.reader import KittiDrive
from laserline.synth.raycast import MeshScene
from laserline.synth.streets import synth_kitti


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        synth_kitti(tmp, frames=args.frames, seed=args.seed, progress=True)
        drive = KittiDrive(tmp, "2011_09_26", "0001")
        with h5py.File(Path(tmp) / "ground_truth.h5", "r") as f:
            true_depth, true_scan = f["depth"][()], f["scan_ranges_m"][()]
        within = {rule: [0, 0] for rule in ("ring", "nearest", "median")}
        worst_cast, worst_exact, n_disputed, gt_ok, gt_n, gt_err = 0.0, 0.0, 0, 0, 0, []
        for i in drive.frames():
            for rule in within:
                s = kitti_sample(tmp, "2011_09_26", "0001", i, KittiPrepOptions(collapse=rule))
                laser, R = s.lasers[0].maps, R_level_cam_from_gravity(s.gravity_cam)
                both = np.isfinite(laser.scan.ranges_m) & np.isfinite(true_scan[i])
                within[rule][0] += int((np.abs(laser.scan.ranges_m - true_scan[i])[both] < 0.05).sum())
                within[rule][1] += int(both.sum())
                if rule == "ring":
                    cam = s.camera
                    t = MeshScene([extruded_scan_mesh(laser.scan_filtered)]).cast(np.zeros(3), cam.pixel_rays() @ R.T)[
                        "t_hit"
                    ]
                    cast = np.clip(np.where(np.isfinite(t), t, 80.0), 0.1, 80.0)
                    diff = np.abs(cast - laser.full)
                    worst_cast = max(worst_cast, float(diff.max()))
                    disputed = np.argwhere(diff > 1e-3)
                    if len(disputed):  # open3d is float32: settle these in float64
                        exact = chord_cast_depth(laser.scan_filtered, cam.pixel_rays()[tuple(disputed.T)] @ R.T)
                        worst_exact = max(worst_exact, float(np.abs(exact - laser.full[tuple(disputed.T)]).max()))
                        n_disputed += len(disputed)
                    proj = s.raw_depth_m
                    m = (proj > 0) & (true_depth[i] > 0)
                    d = np.abs(proj - true_depth[i])[m]
                    gt_ok += int((d < 0.05).sum())
                    gt_n += int(m.sum())
                    gt_err.append(np.median(d))
    print(f"{args.frames} synthetic street frames (seed {args.seed}), band 88 +- 2 deg, 0.2 deg bins")
    for rule, (ok, n) in within.items():
        print(f"  scan '{rule}': {100 * ok / max(n, 1):.2f} % of {n} bins within 5 cm of the true horizontal scan")
    base = within["nearest"][0] / max(within["nearest"][1], 1)
    print(f"  ratio ring / nearest (baseline): {within['ring'][0] / max(within['ring'][1], 1) / max(base, 1e-9):.3f}")
    print(
        f"  reference vs open3d ray cast (Velodyne 0.27 m behind camera 2): max |diff| {1000 * worst_cast:.4f} mm; "
        f"{n_disputed} pixels over 1 mm, all re-cast in float64: max |diff| there {1000 * worst_exact:.4f} mm"
    )
    print(
        f"  projected sweep vs true depth: {100 * gt_ok / max(gt_n, 1):.2f} % of {gt_n} pixels within 5 cm, "
        f"median |diff| per frame {1000 * np.median(gt_err):.2f} mm"
    )


if __name__ == "__main__":
    main()

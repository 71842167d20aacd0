"""``laserline prep-kitti``: KITTI raw drives -> sharded training records (same schema as NYU).

Per frame: gravity from the Velodyne's -z (fixed mount; optionally corrected by the frame's
OXTS roll and pitch), the level frame of camera 2, the 2D scan from the Velodyne points at
polar angle 88 +- 2 deg collapsed to one range per bearing (one recovered ring by default, or
the band's nearest / median), kept with the Velodyne's true origin (0.27 m behind camera 2),
median filter + interpolation, the exact reference depth, and ground truth: the whole sweep
projected into image_02, or the official benchmark maps. A shard never mixes drives, since the
image size differs by date; each shard entry records its own ``image_size``.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from ..datasets.kitti import KittiDrive, read_split_file
from ..errors import FrameError, InputFileError, LaserlineError
from ..geometry.gravity import R_level_cam_from_gravity
from ..geometry.reference import render_reference_depth
from ..geometry.scan import NoReturnsError, filter_scan
from ..geometry.velodyne import (
    COLLAPSE_RULES,
    band_mask,
    project_to_depth,
    recover_rings,
    ring_nearest_polar,
    scan_from_points,
    scan_from_ring,
)
from ..records.writer import write_shard
from .nyu_sample import resize_depth, resize_image
from .shards import run_shard_job, shard_name

__all__ = ["KittiPrepOptions", "prep_kitti", "kitti_frames", "kitti_frame_sample", "right_camera_lines", "KITTI_MAX_DEPTH_M"]

KITTI_MAX_DEPTH_M = 80.0  # the usual cap (Garg et al. / Eigen et al.)


@dataclass(frozen=True)
class KittiPrepOptions:
    polar_deg: float = 88.0
    polar_halfwidth_deg: float = 2.0
    collapse: str = "ring"  # ring | nearest | median
    resolution_deg: float = 0.2  # bearing bins of the full-circle scan
    sizes: tuple[tuple[int, int], ...] = ()
    gt: str = "velodyne"  # velodyne | benchmark
    benchmark_dir: str | None = None  # holds <date>_drive_<NNNN>_sync/proj_depth/groundtruth/image_02/
    gravity: str = "velodyne"  # velodyne | oxts
    velodyne_height_m: float = 1.73  # KITTI's mounting height above the road
    median_window: int = 5
    min_depth_m: float = 0.1
    max_depth_m: float = KITTI_MAX_DEPTH_M
    shard_size: int = 32

    def __post_init__(self) -> None:
        if self.collapse not in COLLAPSE_RULES:
            raise ValueError(f"collapse must be one of {COLLAPSE_RULES}, got {self.collapse!r}")
        if self.gt not in ("velodyne", "benchmark"):
            raise ValueError(f"gt must be velodyne or benchmark, got {self.gt!r}")
        if self.gt == "benchmark" and not self.benchmark_dir:
            raise ValueError("gt=benchmark needs benchmark_dir (the data_depth_annotated train or val folder)")
        if self.gravity not in ("velodyne", "oxts"):
            raise ValueError(f"gravity must be velodyne or oxts, got {self.gravity!r}")
        if not 0 < self.polar_halfwidth_deg < 45 or self.resolution_deg <= 0:
            raise ValueError("polar_halfwidth_deg must be in (0, 45) and resolution_deg positive")


def kitti_frames(
    base: str | os.PathLike,
    split_file: str | os.PathLike | None = None,
    date: str | None = None,
    drive: str | None = None,
    frames: tuple[int, ...] | None = None,
) -> list[tuple[str, str, int]]:
    """(date, drive, frame) to prepare, from a monodepth2 split list or a date/drive/frame range.

    Split lines for the right camera ('r', image_03) are left out (only image_02 is prepared);
    ``right_camera_lines(split_file)`` counts them so the caller can say so. A split line naming a
    drive that is not under base raises an error naming the line's drive."""
    base = Path(base)
    if split_file is not None:
        entries = read_split_file(split_file)
        out = []
        for e in entries:
            if e.side != "l":
                continue
            if not (base / e.date / f"{e.date}_drive_{e.drive}_sync").is_dir():
                raise InputFileError(split_file, f"names drive {e.date}_drive_{e.drive}_sync, which is not under {base}")
            out.append((e.date, e.drive, e.frame))
        return sorted(set(out))
    if date is None or drive is None:
        raise LaserlineError("give a split file, or a date and a drive")
    d = KittiDrive(base, date, drive)
    available = d.frames()
    chosen = available if frames is None else sorted(set(frames))
    return [(date, d.drive, f) for f in chosen]


def right_camera_lines(split_file: str | os.PathLike) -> int:
    """How many lines of a split list name the right camera ('r'), which prep-kitti leaves out."""
    return sum(e.side == "r" for e in read_split_file(split_file))


def _gravity_cam(drive: KittiDrive, frame: int, rule: str) -> np.ndarray:
    R_cam_velo = drive.calib.T_cam2_velo[:3, :3]
    g_velo = np.array([0.0, 0.0, -1.0])
    if rule == "oxts":
        rp = drive.oxts_roll_pitch(frame)
        if rp is None:
            raise FrameError(f"{drive.date}/{drive.drive}/{frame:010d}", "no_oxts", "--gravity oxts but the frame has no OXTS file")
        roll, pitch = rp
        cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
        R_world_imu = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]]) @ np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
        g_imu = R_world_imu.T @ np.array([0.0, 0.0, -1.0])
        g_velo = drive.calib.T_velo_imu[:3, :3] @ g_imu
    g = R_cam_velo @ g_velo
    return g / np.linalg.norm(g)


def kitti_frame_sample(drive: KittiDrive, frame: int, opts: KittiPrepOptions) -> dict:
    """Everything of one frame (arrays + scans), or FrameError naming why it cannot be used."""
    fid = f"{drive.date}/{drive.drive}/{frame:010d}"
    t0 = time.perf_counter()
    try:
        velo = drive.velo(frame)
        rgb = drive.image(frame)
    except InputFileError as exc:
        raise FrameError(fid, "bad_input", str(exc)) from exc
    t1 = time.perf_counter()
    calib = drive.calib
    W, H = calib.image_size
    camera = calib.camera
    g = _gravity_cam(drive, frame, opts.gravity)
    R_lc = R_level_cam_from_gravity(g)
    T_level_velo = np.eye(4)
    T_level_velo[:3, :3] = R_lc
    T_level_velo = T_level_velo @ calib.T_cam2_velo
    pts = velo[:, :3].astype(np.float64)
    band = band_mask(pts, opts.polar_deg, opts.polar_halfwidth_deg) if len(pts) else np.zeros(0, bool)
    if not band.any():
        raise FrameError(fid, "no_scan_returns", f"no Velodyne point at polar angle {opts.polar_deg} +- {opts.polar_halfwidth_deg} deg")
    inc = np.radians(opts.resolution_deg)
    count = int(round(2 * np.pi / inc))
    inc = 2 * np.pi / count
    origin = T_level_velo[:3, 3]
    if opts.collapse == "ring":
        rings = recover_rings(pts)
        ring = ring_nearest_polar(pts, rings, opts.polar_deg, band)
        chosen = band & (rings == ring)  # the window keeps the ring's stray points out
        p_level = pts[chosen] @ T_level_velo[:3, :3].T + origin
        scan = scan_from_ring(p_level, origin, -np.pi, inc, count, height_m=opts.velodyne_height_m)
    else:
        ring = -1
        p_level = pts[band] @ T_level_velo[:3, :3].T + origin
        scan = scan_from_points(p_level, origin, -np.pi, inc, count, opts.collapse, opts.velodyne_height_m)
    try:
        filtered = filter_scan(scan, opts.median_window)
    except NoReturnsError as exc:
        raise FrameError(fid, "no_scan_returns", str(exc)) from exc
    t2 = time.perf_counter()
    reference = render_reference_depth(filtered, camera, R_lc, opts.min_depth_m, opts.max_depth_m)
    t3 = time.perf_counter()
    raw = project_to_depth(pts, calib.P_image02_velo, W, H)
    if opts.gt == "benchmark":
        p = Path(opts.benchmark_dir) / f"{drive.date}_drive_{drive.drive}_sync" / "proj_depth" / "groundtruth" / "image_02" / f"{frame:010d}.png"
        if not p.exists():
            raise FrameError(fid, "no_benchmark_gt", f"{p}: no official ground truth for this frame")
        png = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if png is None or png.dtype != np.uint16 or png.shape != (H, W):
            raise FrameError(fid, "bad_benchmark_gt", f"{p}: expected a {W}x{H} uint16 PNG")
        depth = png.astype(np.float32) / 256.0
    else:
        depth = raw
    return {
        "frame_id": fid, "scene": f"{drive.date}_drive_{drive.drive}", "rgb": rgb, "depth": np.minimum(depth, opts.max_depth_m),
        "raw_depth": np.minimum(raw, opts.max_depth_m), "reference": reference, "scan": scan, "scan_filtered": filtered,
        "gravity_cam": g, "R_level_cam": R_lc, "camera": camera, "ring": ring,
        "band_points": int(band.sum()), "camera_height_m": opts.velodyne_height_m - float(T_level_velo[2, 3]),
        "timings_s": {"read": t1 - t0, "scan": t2 - t1, "render": t3 - t2, "ground_truth": time.perf_counter() - t3},
    }


def _prep_shard(task: dict) -> dict:
    opts: KittiPrepOptions = task["options"]
    out = Path(task["out"])
    drive = KittiDrive(task["base"], task["date"], task["drive"])
    cols: dict[str, list] = {}
    skipped = []
    timings = {"read": 0.0, "scan": 0.0, "render": 0.0, "ground_truth": 0.0, "write": 0.0}

    def put(key, value):
        cols.setdefault(key, []).append(value)

    for frame in task["frames"]:
        try:
            s = kitti_frame_sample(drive, frame, opts)
        except FrameError as exc:
            skipped.append({"frame_id": exc.frame_id, "reason": exc.reason, "problem": exc.problem})
            continue
        for key, v in s["timings_s"].items():
            timings[key] += v
        t0 = time.perf_counter()
        for key in ("rgb", "depth", "raw_depth", "reference", "frame_id", "scene"):
            put(key, s[key])
        put("intrinsics", s["camera"].K.astype(np.float32))
        put("gravity_cam", s["gravity_cam"].astype(np.float32))
        put("camera_height_m", np.float32(s["camera_height_m"]))
        put("scan_ranges", s["scan"].ranges_m.astype(np.float32))
        put("scan_ranges_filtered", s["scan_filtered"].ranges_m.astype(np.float32))
        put("laser_origin_level", np.asarray(s["scan"].origin_level, np.float32))
        put("laser_height_m", np.float32(opts.velodyne_height_m))
        put("laser_valid", np.uint8(1))
        put("quality", json.dumps({"collapse": opts.collapse, "ring": int(s["ring"]), "band_points": s["band_points"],
                                   "gravity_rule": opts.gravity, "flags": []}, sort_keys=True))
        for w, h in opts.sizes:
            name = f"{w}x{h}"
            put(f"rgb_{name}", resize_image(s["rgb"], w, h))
            put(f"depth_{name}", resize_depth(s["depth"], w, h))
            put(f"raw_depth_{name}", resize_depth(s["raw_depth"], w, h))
            put(f"intrinsics_{name}", s["camera"].resize(w, h).K.astype(np.float32))
            put(f"reference_{name}", render_reference_depth(s["scan_filtered"], s["camera"].resize(w, h), s["R_level_cam"],
                                                           opts.min_depth_m, opts.max_depth_m))
        timings["render"] += time.perf_counter() - t0
    t1 = time.perf_counter()
    n = len(cols.get("frame_id", []))
    arrays = {k: (v if isinstance(v[0], str) else np.stack(v)) for k, v in cols.items()} if n else {}
    count = int(round(360.0 / opts.resolution_deg))
    arrays["scan_angles"] = (-np.pi + (2 * np.pi / count) * np.arange(count)).astype(np.float32)
    sha = write_shard(out / shard_name(task["shard"]), arrays, shared=("scan_angles",))
    timings["write"] += time.perf_counter() - t1
    size = list(drive.calib.image_size)
    return {"file": shard_name(task["shard"]), "samples": n, "sha256": sha, "skipped": skipped, "flagged": [],
            "overlays": [], "image_size": size, "drive": f"{task['date']}_drive_{task['drive']}", "timings_s": timings}


def prep_kitti(
    base: str | os.PathLike,
    out: str | os.PathLike,
    frames: list[tuple[str, str, int]],
    options: KittiPrepOptions = KittiPrepOptions(),
    workers: int = 1,
    progress: bool = True,
    split_name: str = "custom",
):
    """Prepare records for (date, drive, frame) triples; resumable; returns a PrepSummary."""
    from .nyu import PrepSummary

    if not frames:
        raise LaserlineError(f"no KITTI frames selected under {base}")
    tasks = []
    by_drive: dict[tuple[str, str], list[int]] = {}
    for date, drive, frame in sorted(frames):
        by_drive.setdefault((date, drive), []).append(frame)
    for (date, drive), fs in sorted(by_drive.items()):
        for i in range(0, len(fs), options.shard_size):
            tasks.append({"base": str(base), "date": date, "drive": drive, "frames": fs[i : i + options.shard_size],
                          "options": options, "out": str(out), "shard": len(tasks)})
    params = asdict(options)
    params["frames_sha256"] = hashlib.sha256(json.dumps(sorted(frames)).encode()).hexdigest()
    calib_sums = {}
    for date in sorted({d for d, _, _ in frames}):
        for name in ("calib_cam_to_cam.txt", "calib_velo_to_cam.txt"):
            p = Path(base) / date / name
            if p.exists():
                calib_sums[f"{date}/{name}"] = hashlib.sha256(p.read_bytes()).hexdigest()
    fields = {
        "dataset": "kitti-raw",
        "split": split_name,
        "image_size": "per shard (differs by date)",
        "sizes": [f"{w}x{h}" for w, h in options.sizes],
        "sizes_layout": "beside: <name>_<W>x<H> datasets in the same shards",
        "params": params,
        "source": {"base": Path(base).name, "calibration_sha256": calib_sums, "frames": len(frames)},
        "laser_height_m": options.velodyne_height_m,
        "frames_requested": len(frames),
    }
    manifest, stats = run_shard_job(out, tasks, _prep_shard, fields, None, workers, progress, [len(t["frames"]) for t in tasks])
    skipped = [s for e in manifest["shards"] for s in e.get("skipped", [])]
    return PrepSummary(Path(out), len(frames), manifest["samples"], skipped, {}, stats["reused_shards"], stats["wall_s"], stats["timings_s"])

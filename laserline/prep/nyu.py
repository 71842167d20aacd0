"""``laserline prep-nyu``: the labeled NYU Depth V2 set -> sharded training records.

Per frame: Gupta normals and checked gravity, the floor (or a given camera height), one
simulated horizontal laser scan per requested height, median filter + interpolation, and the
exact reference depth at full resolution and at every ``--size``. The first height goes into
the base record set; every further height into an overlay set ``laser-<h>m/`` beside it. A
frame whose laser plane meets nothing at the base height is skipped (listed in the manifest);
at an overlay height it keeps its place with an empty scan, a reference of 0 (missing) and
``laser_valid`` 0, and is listed under the overlay shard's ``empty_scans``.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..datasets.nyu import NYU_MAX_DEPTH_M, NyuLabeled, read_nyu_splits
from ..errors import FrameError, InputFileError, LaserlineError
from ..geometry.reference import render_reference_depth
from ..geometry.scan import SENSOR_PRESETS, NoReturnsError, SensorModel, beam_angles
from ..records.manifest import file_sha256
from ..records.writer import write_shard
from .nyu_sample import frame_geometry, laser_sample, resize_depth, resize_image
from .shards import run_shard_job, shard_name

__all__ = ["NyuPrepOptions", "PrepSummary", "prep_nyu", "select_frames", "overlay_dir_name"]


@dataclass(frozen=True)
class NyuPrepOptions:
    """Every option that shapes the records (all of it goes into the manifest and fingerprint)."""

    split: str = "all"  # train | test | all
    frames: tuple[int, ...] | None = None  # 1-based NYU frame numbers, a subset of the split
    heights_m: tuple[float, ...] = (0.8,)
    sizes: tuple[tuple[int, int], ...] = ()
    shard_size: int = 64
    sensor: SensorModel = SENSOR_PRESETS["paper"]
    camera_height_m: float | None = None
    median_window: int = 5
    normal_radius: int = 10
    min_depth_m: float = 0.1
    max_depth_m: float = NYU_MAX_DEPTH_M
    seed: int = 0

    def __post_init__(self) -> None:
        if self.split not in ("train", "test", "all"):
            raise ValueError(f"split must be train, test or all, got {self.split!r}")
        if not self.heights_m or any(h <= 0 for h in self.heights_m):
            raise ValueError(f"heights_m must be positive, got {self.heights_m}")
        if len(set(self.heights_m)) != len(self.heights_m):
            raise ValueError(f"heights_m repeats a height: {self.heights_m}")
        if self.shard_size < 1:
            raise ValueError(f"shard_size must be >= 1, got {self.shard_size}")
        for w, h in self.sizes:
            if w < 8 or h < 8:
                raise ValueError(f"size {w}x{h} is too small")


@dataclass
class PrepSummary:
    out: Path
    frames_requested: int
    samples_written: int
    skipped: list[dict]
    flagged: dict[str, int]
    reused_shards: int
    wall_s: float
    timings_s: dict[str, float] = field(default_factory=dict)
    skipped_scenes: list[dict] = field(default_factory=list)  # raw scenes that could not be used

    def lines(self) -> list[str]:
        done = self.frames_requested - len(self.skipped)
        per = self.wall_s / max(1, self.frames_requested)
        out = [
            f"records: {self.out}",
            f"frames requested {self.frames_requested}, samples written {self.samples_written}, "
            f"skipped {len(self.skipped)}, shards reused from an earlier run {self.reused_shards}",
        ]
        if self.flagged:
            out.append("flagged (written, with the flag in 'quality'): " + ", ".join(f"{k} {v}" for k, v in sorted(self.flagged.items())))
        for s in self.skipped[:20]:
            out.append(f"  skipped frame {s['frame_id']}: {s['reason']}: {s['problem']}")
        if len(self.skipped) > 20:
            out.append(f"  ... and {len(self.skipped) - 20} more (see manifest.json)")
        for s in self.skipped_scenes:
            out.append(f"  skipped scene {s['scene']}: {s['problem']}")
        if self.timings_s and done:
            stages = ", ".join(f"{k} {1000 * v / done:.0f}" for k, v in self.timings_s.items())
            out.append(f"time per frame (ms, summed over workers): {stages}")
        out.append(f"wall time {self.wall_s:.1f} s ({1000 * per:.0f} ms per frame)")
        return out


def overlay_dir_name(height_m: float) -> str:
    return f"laser-{height_m:.2f}m"


def select_frames(n_frames: int, splits_path: str | os.PathLike | None, split: str, frames: tuple[int, ...] | None) -> np.ndarray:
    """0-based indices of the frames to prepare, sorted: the split, narrowed to ``frames``."""
    if split == "all":
        chosen = np.arange(n_frames)
    else:
        if splits_path is None:
            raise LaserlineError(f"--split {split} needs --splits (NYU's splits.mat)")
        chosen = read_nyu_splits(splits_path, n_frames)[split]
    if frames is not None:
        wanted = np.asarray(sorted(set(frames)), np.int64) - 1
        outside = np.setdiff1d(wanted, chosen)
        if outside.size:
            where = f"the {split} split" if split != "all" else f"the labeled set (1..{n_frames})"
            raise LaserlineError(f"frame(s) {', '.join(str(i + 1) for i in outside[:10])} not in {where}")
        chosen = wanted
    return chosen


def _quality(geom, flags: list[str] | None = None) -> str:
    g, f = geom.gravity, geom.floor
    return json.dumps(
        {
            "gravity_rule": g.rule,
            "gravity_support": round(float(g.support), 4),
            "gupta_gravity_cam": None if g.gupta_gravity_cam is None else [round(float(v), 6) for v in g.gupta_gravity_cam],
            "floor_rule": f.rule,
            "floor_confidence": round(float(f.confidence), 4),
            "floor_support_px": f.support_px,
            "flags": list(geom.flags) if flags is None else list(flags),
        },
        sort_keys=True,
    )


def _size_name(w: int, h: int) -> str:
    return f"{w}x{h}"


def _prep_shard(task: dict) -> dict:
    """Worker: prepare the frames of one shard and write it (plus its overlay shards)."""
    reader: NyuLabeled = task["reader"]
    opts: NyuPrepOptions = task["options"]
    out = Path(task["out"])
    angle_min, inc, beams = beam_angles(opts.sensor)
    base_cols: dict[str, list] = {}
    over_cols: list[dict[str, list]] = [{} for _ in opts.heights_m[1:]]
    skipped, flagged = [], []
    empty_scans: list[list[str]] = [[] for _ in opts.heights_m[1:]]
    timings = {k: 0.0 for k in ("read", "normals", "gravity", "floor", "scan", "render", "write")}

    def put(cols, key, value):
        cols.setdefault(key, []).append(value)

    accel_limit_deg = task.get("accel_disagree_deg", 5.0)
    for idx in task["indices"]:
        t0 = time.perf_counter()
        try:
            frame = reader.frame(int(idx))
        except InputFileError as exc:
            if not task.get("skip_bad_files"):  # the labeled .mat: a bad read is a bad input file
                raise
            skipped.append({"frame_id": reader.frame_id(int(idx)), "reason": "bad_file", "problem": str(exc)})
            continue
        finally:
            timings["read"] += time.perf_counter() - t0
        try:
            if np.mean(frame.depth_m > 0) < 0.01:
                raise FrameError(frame.frame_id, "no_valid_depth", "less than 1% of the pixels have depth")
            geom = frame_geometry(frame.depth_m, frame.raw_depth_m, frame.camera, opts.camera_height_m, opts.normal_radius)
            for key, v in geom.timings_s.items():
                timings[key] += v
            lasers = []
            for k_h, h in enumerate(opts.heights_m):
                rng = np.random.default_rng([opts.seed, int(idx), int(round(h * 1000))])
                try:
                    ls = laser_sample(geom, frame.camera, h, opts.sensor, rng, opts.median_window, opts.min_depth_m, opts.max_depth_m)
                except NoReturnsError as exc:
                    if k_h == 0:  # the base height: no reference, no sample
                        raise FrameError(frame.frame_id, "no_scan_returns", f"laser at {h:.2f} m: {exc}") from exc
                    lasers.append(None)  # an overlay height: an empty scan, marked laser_valid 0
                    continue
                timings["scan"] += ls.timings_s["scan"]
                t1 = time.perf_counter()
                refs = {}
                for w, hh in opts.sizes:
                    refs[_size_name(w, hh)] = render_reference_depth(
                        ls.scan_filtered, frame.camera.resize(w, hh), geom.R_level_cam, opts.min_depth_m, opts.max_depth_m
                    )
                timings["render"] += ls.timings_s["render"] + time.perf_counter() - t1
                lasers.append((ls, refs))
        except FrameError as exc:
            skipped.append({"frame_id": exc.frame_id, "reason": exc.reason, "problem": exc.problem})
            continue
        frame_flags = list(geom.flags) + list(getattr(frame, "flags", ()))
        c = base_cols
        g_accel = getattr(frame, "gravity_accel_cam", None)
        if g_accel is not None:  # raw frames: the accelerometer's gravity as a second opinion
            cosine = float(np.clip(np.dot(g_accel, geom.gravity.gravity_cam), -1.0, 1.0)) if np.isfinite(g_accel).all() else np.nan
            angle = float(np.degrees(np.arccos(cosine))) if np.isfinite(cosine) else float("nan")
            if not angle <= accel_limit_deg:
                frame_flags.append("accel_disagrees")
            put(c, "gravity_accel_cam", np.asarray(g_accel, np.float32))
            put(c, "gravity_accel_angle_deg", np.float32(angle))
        for key, value in getattr(frame, "extras", {}).items():
            put(c, key, value)
        flagged.extend(frame_flags)
        put(c, "rgb", frame.rgb)
        put(c, "depth", frame.depth_m.astype(np.float32))
        put(c, "raw_depth", frame.raw_depth_m.astype(np.float32))
        put(c, "intrinsics", frame.camera.K.astype(np.float32))
        put(c, "gravity_cam", geom.gravity.gravity_cam.astype(np.float32))
        put(c, "camera_height_m", np.float32(geom.floor.camera_height_m))
        put(c, "frame_id", frame.frame_id)
        put(c, "scene", frame.scene)
        put(c, "quality", _quality(geom, frame_flags))
        for w, hh in opts.sizes:
            name = _size_name(w, hh)
            put(c, f"rgb_{name}", resize_image(frame.rgb, w, hh))
            put(c, f"depth_{name}", resize_depth(frame.depth_m, w, hh))
            put(c, f"raw_depth_{name}", resize_depth(frame.raw_depth_m, w, hh))
            put(c, f"intrinsics_{name}", frame.camera.resize(w, hh).K.astype(np.float32))
        for k_h, (cols, laser) in enumerate(zip([base_cols] + over_cols, lasers)):
            h = opts.heights_m[k_h]
            if laser is None:
                empty_scans[k_h - 1].append(frame.frame_id)
                nan = np.full(beams, np.nan, np.float32)
                put(cols, "reference", np.zeros(frame.depth_m.shape, np.float32))  # 0 = missing
                for w, hh in opts.sizes:
                    put(cols, f"reference_{_size_name(w, hh)}", np.zeros((hh, w), np.float32))
                put(cols, "scan_ranges", nan)
                put(cols, "scan_ranges_filtered", nan)
                put(cols, "laser_origin_level", np.array([0.0, 0.0, h - geom.floor.camera_height_m], np.float32))
                put(cols, "laser_height_m", np.float32(h))
                put(cols, "laser_valid", np.uint8(0))
                continue
            ls, refs = laser
            put(cols, "reference", ls.reference_m)
            for name, ref in refs.items():
                put(cols, f"reference_{name}", ref)
            put(cols, "scan_ranges", ls.scan.ranges_m.astype(np.float32))
            put(cols, "scan_ranges_filtered", ls.scan_filtered.ranges_m.astype(np.float32))
            put(cols, "laser_origin_level", np.asarray(ls.scan.origin_level, np.float32))
            put(cols, "laser_height_m", np.float32(ls.height_m))
            put(cols, "laser_valid", np.uint8(1))

    t2 = time.perf_counter()
    angles = (angle_min + inc * np.arange(beams)).astype(np.float32)

    def stack(cols: dict[str, list]) -> dict:
        arrays = {k: (v if isinstance(v[0], str) else np.stack(v)) for k, v in cols.items()}
        arrays["scan_angles"] = angles
        return arrays

    k = task["shard"]
    n = len(task["indices"]) - len(skipped)
    base_arrays = stack(base_cols) if n else {"scan_angles": angles}
    sha = write_shard(out / shard_name(k), base_arrays, shared=("scan_angles",))
    overlays = []
    for h, cols in zip(opts.heights_m[1:], over_cols):
        rel = f"{overlay_dir_name(h)}/{shard_name(k)}"
        osha = write_shard(out / rel, stack(cols) if n else {"scan_angles": angles}, shared=("scan_angles",))
        overlays.append({"file": rel, "sha256": osha, "empty_scans": empty_scans[len(overlays)]})
    timings["write"] += time.perf_counter() - t2
    return {
        "file": shard_name(k),
        "samples": n,
        "sha256": sha,
        "skipped": skipped,
        "flagged": flagged,
        "overlays": overlays,
        "timings_s": timings,
    }


def _source_fingerprint(path: Path) -> dict:
    """Identity of a large input file without reading all of it: size + sha256 of both ends."""
    size = path.stat().st_size
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        h.update(fh.read(1 << 20))
        fh.seek(max(0, size - (1 << 20)))
        h.update(fh.read(1 << 20))
    return {"name": path.name, "size": size, "ends_sha256": h.hexdigest()}


def prep_nyu(
    mat_path: str | os.PathLike,
    out: str | os.PathLike,
    options: NyuPrepOptions = NyuPrepOptions(),
    splits_path: str | os.PathLike | None = None,
    workers: int = 1,
    progress: bool = True,
) -> PrepSummary:
    """Prepare records from the labeled .mat (see the module doc); resumable; returns a summary."""
    reader = NyuLabeled(mat_path)
    indices = select_frames(len(reader), splits_path, options.split, options.frames)
    if len(indices) == 0:
        raise LaserlineError(f"no frames selected from {mat_path} (split {options.split})")
    chunks = [indices[i : i + options.shard_size] for i in range(0, len(indices), options.shard_size)]
    tasks = [{"reader": reader, "options": options, "out": str(out), "shard": k, "indices": c.tolist()} for k, c in enumerate(chunks)]
    params = asdict(options)
    params["frames"] = None if options.frames is None else sorted(options.frames)
    params["indices_sha256"] = hashlib.sha256(np.asarray(indices, np.int64).tobytes()).hexdigest()
    source = {"mat": _source_fingerprint(Path(mat_path))}
    if splits_path is not None and options.split != "all":
        source["splits_sha256"] = file_sha256(splits_path)
    fields = {
        "dataset": "nyu-labeled",
        "split": options.split,
        "image_size": [reader.width, reader.height],
        "sizes": [_size_name(w, h) for w, h in options.sizes],
        "sizes_layout": "beside: <name>_<W>x<H> datasets in the same shards",
        "params": params,
        "source": source,
        "laser_height_m": options.heights_m[0],
        "frames_requested": int(len(indices)),
    }
    overlays = {overlay_dir_name(h): {"laser_height_m": h} for h in options.heights_m[1:]}
    manifest, stats = run_shard_job(
        out, tasks, _prep_shard, fields, overlays, workers, progress, [len(c) for c in chunks]
    )
    skipped = [s for e in manifest["shards"] for s in e.get("skipped", [])]
    flagged: dict[str, int] = {}
    for e in manifest["shards"]:
        for f in e.get("flagged", []):
            flagged[f] = flagged.get(f, 0) + 1
    return PrepSummary(Path(out), len(indices), manifest["samples"], skipped, flagged, stats["reused_shards"], stats["wall_s"], stats["timings_s"])

"""The combined reference (``prep-nyu --combine-lasers``) against each single laser's, per height band.

    python benchmarks/reference_combined.py --frames 100 --seed 0 [--heights 0.2,0.8] [--data DIR]

Synthetic rooms (``laserline synth nyu``: exact depth) are prepared with a laser at each height
and ``--combine-lasers``, as the CLI does. Each reference is scored against the exact depth,
pixel-pooled rms over every valid pixel (depth > 0, <= 10 m) of the frames written, split by
the height of the pixel's true 3D point above the floor (true gravity and camera height from
ground_truth.h5). The baseline, measured in the same run on the same pixels, is each laser
alone. Two other per-ray rules are scored beside the one laserline uses (geometry/combine.py:
the first exit from the bands' free space): "nearest plane at hit" (per pixel, the single
reference whose own hit point lies nearest its laser's plane in height) and "+ steps" (the same,
with the step at each halfway height as a further candidate, half the planes' gap from both;
two lasers only). Both are computed here from the stored (clipped) single references.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from laserline.geometry.camera import PinholeCamera
from laserline.geometry.gravity import R_level_cam_from_gravity, height_above_floor, ray_rise
from laserline.records import RecordSet
from laserline.sources.nyu.prep import NyuPrepOptions, overlay_dir_name, prep_nyu
from laserline.synth.nyu import GroundTruth, synth_nyu

BANDS_M = (0.0, 0.5, 1.0, 1.5, np.inf)  # heights above the floor: 0-0.5, 0.5-1.0, 1.0-1.5, > 1.5 m
MAX_DEPTH_M = 10.0


def nearest_plane_at_hit(singles: np.ndarray, heights_m: list[float], hit_height_m: np.ndarray) -> np.ndarray:
    """The alternative rule: per pixel the single reference whose hit point's height above the
    floor (``hit_height_m`` (K, H, W)) lies nearest its own laser's height."""
    k = np.abs(hit_height_m - np.asarray(heights_m)[:, None, None]).argmin(axis=0)
    return np.take_along_axis(singles, k[None], axis=0)[0]


def nearest_plane_with_steps(
    singles: np.ndarray, heights_m: list[float], hit_height_m: np.ndarray, camera_height_m: float, rise: np.ndarray
) -> np.ndarray:
    """Two lasers: the nearest-plane rule with the step at the halfway height m as a candidate,
    where the ray passes from in front of one surface to behind the other as it crosses m."""
    order = np.argsort(heights_m)
    lo, hi = heights_m[order[0]], heights_m[order[1]]
    t_lo, t_hi = singles[order[0]], singles[order[1]]
    m = 0.5 * (lo + hi)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_m = (m - camera_height_m) / rise
    step = (t_m > 0) & (((rise < 0) & (t_hi > t_m) & (t_lo < t_m)) | ((rise > 0) & (t_lo > t_m) & (t_hi < t_m)))
    cost = np.concatenate(
        [np.abs(hit_height_m - np.asarray(heights_m)[:, None, None]), np.where(step, 0.5 * (hi - lo), np.inf)[None]]
    )
    cands = np.concatenate([singles, np.where(step, t_m, np.inf)[None]])
    return np.clip(np.take_along_axis(cands, cost.argmin(axis=0)[None], axis=0)[0], 0.1, MAX_DEPTH_M)


def parse_args() -> argparse.Namespace:
    """The command line: frame count, seed, laser heights, an optional data set and the workers."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--heights", default="0.2,0.8", help="laser heights above the floor, metres, comma-separated")
    ap.add_argument("--data", type=Path, default=None, help="reuse a synthetic set made by `laserline synth nyu`")
    ap.add_argument("--workers", type=int, default=1)
    return ap.parse_args()


def reference_names(heights: list[float]) -> list[str]:
    """The table's rows: each laser alone, the alternative rules, and the combined reference."""
    two = len(heights) == 2
    return (
        [f"{h:.2f} m alone" for h in heights]
        + ["nearest plane at hit"]
        + ["  + steps"] * two
        + ["combined (laserline)"]
    )


def alternative_rule_maps(
    s: dict, lasers: list[tuple[np.ndarray, bool]], singles: np.ndarray, heights: list[float], depth: np.ndarray
) -> list[np.ndarray]:
    """The per-ray rules scored beside laserline's: nearest plane at hit and, for two lasers, + steps."""
    # the records' own gravity and camera height place each single reference's hit point
    hit_h = np.stack(
        [height_above_floor(r, s["intrinsics"], s["gravity_cam"], float(s["camera_height_m"])) for r, _ in lasers]
    )
    ok_k = [k for k, (_, ok) in enumerate(lasers) if ok]
    alt = nearest_plane_at_hit(singles[ok_k], [heights[k] for k in ok_k], hit_h[ok_k])
    others = [alt]
    if len(heights) == 2:
        rise = ray_rise(
            PinholeCamera.from_matrix(s["intrinsics"], depth.shape[1], depth.shape[0]),
            R_level_cam_from_gravity(np.asarray(s["gravity_cam"], np.float64)),
        )
        others.append(
            alt
            if len(ok_k) < 2
            else nearest_plane_with_steps(singles, heights, hit_h, float(s["camera_height_m"]), rise)
        )
    return others


def frame_maps(
    base: RecordSet, overlays: list[RecordSet], truth: GroundTruth, i: int, heights: list[float]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[np.ndarray], int]:
    """Sample i's exact depth, its valid pixels, their true heights, every reference scored and its empty scans."""
    s = base.row(
        i,
        [
            "depth",
            "intrinsics",
            "reference",
            "reference_combined",
            "frame_id",
            "gravity_cam",
            "camera_height_m",
        ],
    )
    j = int(s["frame_id"]) - 1  # NYU frame ids are 1-based
    depth = s["depth"].astype(np.float64)
    valid = (depth > 0) & (depth <= MAX_DEPTH_M)
    true_h = height_above_floor(
        s["depth"], s["intrinsics"], truth.data["gravity_cam"][j], float(truth.data["camera_height_m"][j])
    )
    lasers = [(s["reference"], True)] + [
        (o.row(i, ["reference"])["reference"], bool(o.row(i, ["laser_valid"])["laser_valid"])) for o in overlays
    ]
    empty = sum(not ok for _, ok in lasers)
    singles = np.stack([r.astype(np.float64) for r, _ in lasers])
    others = alternative_rule_maps(s, lasers, singles, heights, depth)
    maps = list(singles) + others + [s["reference_combined"].astype(np.float64)]
    return depth, valid, true_h, maps, empty


def score_references(data: Path, out: Path, heights: list[float], n_maps: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Squared errors per reference and height band, pixels per band, and the empty overlay scans."""
    truth = GroundTruth(data / "ground_truth.h5")
    base = RecordSet(out)
    overlays = [RecordSet(out / overlay_dir_name(h)) for h in heights[1:]]
    sq = np.zeros((n_maps, len(BANDS_M) - 1))
    count = np.zeros(len(BANDS_M) - 1, np.int64)
    empty = 0
    for i in range(len(base)):
        depth, valid, true_h, maps, frame_empty = frame_maps(base, overlays, truth, i, heights)
        empty += frame_empty
        for b in range(len(BANDS_M) - 1):
            m = valid & (true_h >= BANDS_M[b]) & (true_h < BANDS_M[b + 1])
            count[b] += int(m.sum())
            for k, ref in enumerate(maps):
                sq[k, b] += float(((ref[m] - depth[m]) ** 2).sum())
    return sq, count, empty


def print_table(
    args: argparse.Namespace,
    heights: list[float],
    names: list[str],
    samples_written: int,
    empty: int,
    count: np.ndarray,
    rms: np.ndarray,
    all_rms: np.ndarray,
) -> None:
    """The rms table per height band, with the combined reference's ratio to the best single one."""
    band_names = [f"{lo:g}-{hi:g} m" if np.isfinite(hi) else f"> {lo:g} m" for lo, hi in zip(BANDS_M[:-1], BANDS_M[1:])]
    source = f"set {args.data}" if args.data else f"synth_nyu seed {args.seed}"
    print(
        f"{samples_written} frames ({source}), lasers at {', '.join(f'{h:g}' for h in heights)} m"
        f" ({empty} empty overlay scans); rms (m) against the exact depth, pixel-pooled, by true height above the floor"
    )
    head = f"{'reference':<24}" + "".join(f"{n:>12}" for n in band_names) + f"{'all':>10}"
    print(head + "\n" + "-" * len(head))
    print(f"{'pixels':<24}" + "".join(f"{c:>12d}" for c in count) + f"{count.sum():>10d}")
    for k, name in enumerate(names):
        print(f"{name:<24}" + "".join(f"{v:>12.3f}" for v in rms[k]) + f"{all_rms[k]:>10.3f}")
    best_single = rms[: len(heights)].min(axis=0)
    print(
        f"{'combined / best single':<24}"
        + "".join(f"{v:>12.3f}" for v in rms[-1] / best_single)
        + f"{all_rms[-1] / all_rms[: len(heights)].min():>10.3f}"
    )


def main() -> None:
    """Prepare the records with combined lasers, score every reference per height band, print the table."""
    args = parse_args()
    heights = [float(h) for h in args.heights.split(",")]

    with tempfile.TemporaryDirectory() as tmp:
        data = args.data or synth_nyu(
            Path(tmp) / "synth", frames=args.frames, seed=args.seed, laser_heights_m=tuple(heights)
        )
        out = Path(tmp) / "records"
        summary = prep_nyu(
            data / "nyu_depth_v2_labeled.mat",
            out,
            NyuPrepOptions(heights_m=tuple(heights), combine_lasers=True),
            workers=args.workers,
            progress=False,
        )
        names = reference_names(heights)
        sq, count, empty = score_references(data, out, heights, len(names))
        all_rms = np.sqrt(sq.sum(axis=1) / count.sum())
        rms = np.sqrt(sq / np.maximum(count, 1))

    print_table(args, heights, names, summary.samples_written, empty, count, rms, all_rms)


if __name__ == "__main__":
    main()

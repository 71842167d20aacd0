"""Height sweeps (the paper's Figure 6): metrics over the pixels whose ground-truth 3D point lies
in a thin band at each height above the floor.

The sweep set is an overlay of a test record set: per sample ``height_above_floor_m`` (H, W)
float32 (NaN where there is no ground truth), from the depth, the intrinsics, ``gravity_cam``
and ``camera_height_m``; ``sweep.json`` lists the heights and the band's half-width.

As an option (``mount_laser``) the overlay also holds new reference maps with the laser mounted
at each height; a model is then scored on the whole image at each mounting height (the "mounted"
set), beside the band of pixels at each height under the records' own laser (the "band" set).
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import numpy as np

from ..errors import LaserlineError
from ..geometry.camera import PinholeCamera
from ..geometry.gravity import R_level_cam_from_gravity
from ..records import RecordSet
from ..records.manifest import SCHEMA_VERSION, Manifest, fingerprint, write_json_atomic
from ..records.writer import write_shard
from .metrics import METRIC_NAMES

__all__ = ["height_above_floor", "mounted_references", "make_sweep", "read_sweep", "write_sweep_csv", "write_sweep_report", "plot_sweep"]


def height_above_floor(depth_m: np.ndarray, K: np.ndarray, gravity_cam: np.ndarray, camera_height_m: float) -> np.ndarray:
    """(H, W) height of each pixel's 3D point above the floor plane; NaN where depth is 0."""
    h, w = depth_m.shape
    cam = PinholeCamera.from_matrix(K, w, h)
    up = R_level_cam_from_gravity(np.asarray(gravity_cam, float))[2]
    z = (cam.pixel_rays() @ up) * depth_m
    return np.where(depth_m > 0, camera_height_m + z, np.nan).astype(np.float32)


def mounted_references(sample: dict, heights_m: list[float], sizes: list[str], sensor, median_window: int,
                       min_depth_m: float, max_depth_m: float, rng_seed: list[int]) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Reference maps with the laser mounted at each height above the floor, simulated from the
    sample's own depth, gravity and floor as prep-nyu does: ({"<size>": (n_heights, h, w)},
    laser_valid (n_heights,) uint8: 0 where the laser plane meets nothing, its maps 0)."""
    from ..geometry.reference import render_reference_depth
    from ..geometry.scan import NoReturnsError, filter_scan, simulate_scan_from_depth

    depth = np.asarray(sample["depth"], np.float64)
    h, w = depth.shape
    cam = PinholeCamera.from_matrix(sample["intrinsics"], w, h)
    R = R_level_cam_from_gravity(np.asarray(sample["gravity_cam"], float))
    points = (cam.pixel_rays().reshape(-1, 3) @ R.T).reshape(h, w, 3) * depth[..., None]
    cams = {size: cam.resize(*(int(v) for v in size.split("x"))) if size != "full" else cam for size in sizes}
    maps = {size: np.zeros((len(heights_m), c.height, c.width), np.float32) for size, c in cams.items()}
    valid = np.zeros(len(heights_m), np.uint8)
    for k, hm in enumerate(heights_m):
        rng = np.random.default_rng([*rng_seed, int(round(hm * 1000))])
        scan = simulate_scan_from_depth(points, depth > 0, float(sample["camera_height_m"]), hm, sensor, rng)
        try:
            filtered = filter_scan(scan, median_window)
        except NoReturnsError:
            continue
        valid[k] = 1
        for size, c in cams.items():
            maps[size][k] = render_reference_depth(filtered, c, R, min_depth_m, max_depth_m)
    return maps, valid


def make_sweep(records: str | os.PathLike, out: str | os.PathLike, heights_m: list[float], band_half_width_m: float = 0.05,
               mount_laser: bool = False, progress: bool = True) -> Path:
    """Write the sweep overlay of a record set (one shard per base shard) and sweep.json.

    With ``mount_laser`` the overlay also holds, per sample, new reference maps with the laser at
    each height (``mounted_reference[_<size>]``, (n_heights, H, W), at every size the records
    have, or at full resolution where they have none), simulated with the records' own sensor
    model and filter (NYU records only: a KITTI Velodyne cannot be re-mounted after the fact)."""
    from tqdm import tqdm

    rs = RecordSet(records, verify=True)
    m = rs.manifest
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    mount = None
    if mount_laser:
        params = m.get("params", {})
        if "sensor" not in params or m.get("dataset") == "kitti-raw":
            raise LaserlineError(f"{records}: --mount-laser needs records simulated from depth (prep-nyu); "
                                 f"these are {m.get('dataset')!r}")
        from ..geometry.scan import SensorModel

        mount = {"sensor": SensorModel(**params["sensor"]), "median_window": int(params.get("median_window", 5)),
                 "min_depth_m": float(params.get("min_depth_m", 0.1)), "max_depth_m": float(params.get("max_depth_m", 10.0)),
                 "sizes": list(m.get("sizes") or []) or ["full"], "seed": int(params.get("seed", 0))}
    columns_by_shard: list[dict[str, list]] = [{} for _ in rs.shards]
    for i in tqdm(range(len(rs)), desc="sweep", unit="sample", disable=not progress):
        # samples in order, so each shard's maps come in its own order
        s = rs.sample(i, ["depth", "intrinsics", "gravity_cam", "camera_height_m"])
        cols = columns_by_shard[rs.locate(i)[0]]
        hmap = height_above_floor(s["depth"], s["intrinsics"], s["gravity_cam"], float(s["camera_height_m"]))
        cols.setdefault("height_above_floor_m", []).append(hmap)
        if mount is not None:
            maps, valid = mounted_references(s, heights_m, mount["sizes"], mount["sensor"], mount["median_window"],
                                             mount["min_depth_m"], mount["max_depth_m"], [mount["seed"], i])
            for size, stack in maps.items():
                cols.setdefault("mounted_reference" + ("" if size == "full" else f"_{size}"), []).append(stack)
            cols.setdefault("mounted_laser_valid", []).append(valid)
    shards = []
    for entry, cols in zip(rs.shards, columns_by_shard):
        arrays = {k: np.stack(v) for k, v in cols.items()} if cols else {"height_above_floor_m": np.zeros((0, 1, 1), np.float32)}
        sha = write_shard(out / entry["file"], arrays)
        shards.append({"file": entry["file"], "samples": entry["samples"], "sha256": sha})
    spec = {"heights_m": [float(h) for h in heights_m], "band_half_width_m": float(band_half_width_m), "mounted": mount is not None}
    Manifest({
        "schema_version": SCHEMA_VERSION, "kind": "overlay", "dataset": m.get("dataset"),
        "split": m.get("split"), "base": {"fingerprint": m["fingerprint"], "path": str(Path(records).resolve())},
        "fingerprint": fingerprint({"base": m["fingerprint"], **spec}), "shards": shards,
        "samples": len(rs), "sweep": spec,
    }).save(out)
    write_json_atomic(out / "sweep.json", {**spec, "records": str(Path(records).resolve())})
    return out


def read_sweep(directory: str | os.PathLike) -> tuple[RecordSet, dict]:
    """(records with the sweep overlay, sweep spec)."""
    d = Path(directory)
    spec = json.loads((d / "sweep.json").read_text())
    return RecordSet(spec["records"], overlay=d), spec


def write_sweep_csv(path: str | os.PathLike, rows: list[dict]) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=["model", "set", "height_m", "pixels", *METRIC_NAMES])
        w.writeheader()
        for r in rows:
            w.writerow(r)


SET_TITLES = {"band": "pixels in a band at each height, laser as recorded", "mounted": "whole image, laser mounted at each height"}


def write_sweep_report(sweep_dir: str | os.PathLike, rows: list[dict], note: str = "") -> list[Path]:
    """sweep.csv, and a six-panel plot per set: sweep.png (band), sweep_mounted.png; their paths."""
    d = Path(sweep_dir)
    write_sweep_csv(d / "sweep.csv", rows)
    paths = [d / "sweep.csv"]
    for kind in sorted({r["set"] for r in rows}):
        png = d / ("sweep.png" if kind == "band" else f"sweep_{kind}.png")
        plot_sweep(png, [r for r in rows if r["set"] == kind], f"{SET_TITLES.get(kind, kind)}{note}")
        paths.append(png)
    return paths


def plot_sweep(path: str | os.PathLike, rows: list[dict], title: str) -> None:
    """Six panels (rms, rel, log10, delta1-3 against height), one line per model."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(13, 7))
    models = sorted({r["model"] for r in rows})
    for ax, name in zip(axes.ravel(), METRIC_NAMES):
        for m in models:
            pts = sorted((r["height_m"], r[name]) for r in rows if r["model"] == m and r[name] == r[name])
            if pts:
                ax.plot(*zip(*pts), marker="o", label=m)
        ax.set_xlabel("height above floor (m)")
        ax.set_title(name)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)

"""Height sweeps (the paper's Figure 6): metrics over the pixels whose ground-truth 3D point lies
in a thin band at each height above the floor.

The sweep set is an overlay of a test record set: per sample ``height_above_floor_m`` (H, W)
float32 (NaN where there is no ground truth), from the depth, the intrinsics, ``gravity_cam``
and ``camera_height_m``; ``sweep.json`` lists the heights and the band's half-width.
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import numpy as np

from ..geometry.camera import PinholeCamera
from ..geometry.gravity import R_level_cam_from_gravity
from ..records import RecordSet
from ..records.manifest import SCHEMA_VERSION, Manifest, fingerprint, write_json_atomic
from ..records.writer import write_shard
from .metrics import METRIC_NAMES

__all__ = ["height_above_floor", "make_sweep", "read_sweep", "write_sweep_csv", "plot_sweep"]


def height_above_floor(depth_m: np.ndarray, K: np.ndarray, gravity_cam: np.ndarray, camera_height_m: float) -> np.ndarray:
    """(H, W) height of each pixel's 3D point above the floor plane; NaN where depth is 0."""
    h, w = depth_m.shape
    cam = PinholeCamera.from_matrix(K, w, h)
    up = R_level_cam_from_gravity(np.asarray(gravity_cam, float))[2]
    z = (cam.pixel_rays() @ up) * depth_m
    return np.where(depth_m > 0, camera_height_m + z, np.nan).astype(np.float32)


def make_sweep(records: str | os.PathLike, out: str | os.PathLike, heights_m: list[float], band_half_width_m: float = 0.05) -> Path:
    """Write the sweep overlay of a record set (one shard per base shard) and sweep.json."""
    rs = RecordSet(records, verify=True)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    maps_by_shard: list[list[np.ndarray]] = [[] for _ in rs.shards]
    for i in range(len(rs)):  # samples in order, so each shard's maps come in its own order
        s = rs.sample(i, ["depth", "intrinsics", "gravity_cam", "camera_height_m"])
        h = height_above_floor(s["depth"], s["intrinsics"], s["gravity_cam"], float(s["camera_height_m"]))
        maps_by_shard[rs.locate(i)[0]].append(h)
    shards = []
    for entry, maps in zip(rs.shards, maps_by_shard):
        arrays = {"height_above_floor_m": np.stack(maps)} if maps else {"height_above_floor_m": np.zeros((0, 1, 1), np.float32)}
        sha = write_shard(out / entry["file"], arrays)
        shards.append({"file": entry["file"], "samples": entry["samples"], "sha256": sha})
    spec = {"heights_m": [float(h) for h in heights_m], "band_half_width_m": float(band_half_width_m)}
    Manifest({
        "schema_version": SCHEMA_VERSION, "kind": "overlay", "dataset": rs.manifest.get("dataset"),
        "split": rs.manifest.get("split"), "base": {"fingerprint": rs.manifest["fingerprint"], "path": str(Path(records).resolve())},
        "fingerprint": fingerprint({"base": rs.manifest["fingerprint"], **spec}), "shards": shards,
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
        w = csv.DictWriter(fh, fieldnames=["model", "height_m", "pixels", *METRIC_NAMES])
        w.writeheader()
        for r in rows:
            w.writerow(r)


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

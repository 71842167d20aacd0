"""The Figure-7-like picture of one sample: the image with the lasers drawn on it, and the 2D
obstacle map (top view of the level frame) with every source in its own colour, the ground
truth's occupied cells, the camera's field of view and range rings (matplotlib, Agg)."""

from __future__ import annotations

import os

import numpy as np

from ..geometry.camera import PinholeCamera
from ..geometry.gravity import R_level_cam_from_gravity
from ..geometry.obstacles import GridSpec
from ..geometry.scan import LaserScan

__all__ = ["obstacle_figure", "source_colour"]

_FIXED = {"ground_truth": "black"}
_CYCLE = [
    "tab:red",
    "tab:blue",
    "tab:green",
    "tab:orange",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:olive",
    "tab:cyan",
]


def source_colour(name: str, order: list[str]) -> str:
    """The colour of a source: black for the ground truth, else the next of a fixed cycle."""
    if name in _FIXED:
        return _FIXED[name]
    others = [s for s in order if s not in _FIXED]
    return _CYCLE[others.index(name) % len(_CYCLE)]


def obstacle_figure(
    path: str | os.PathLike,
    rgb: np.ndarray,
    camera: PinholeCamera,
    gravity_cam: np.ndarray,
    scans: dict[str, LaserScan],
    bearings_rad: np.ndarray,
    ranges_m: dict[str, np.ndarray],
    truth_grid: np.ndarray,
    grid: GridSpec,
    fov_rad: tuple[float, float],
    range_m: float,
    title: str = "",
) -> None:
    """Write the figure to ``path`` (PNG). scans: the lasers to draw on the image ({source: scan});
    ranges_m: {source: (B,) virtual scan over bearings_rad (B,)}; truth_grid (rows, cols) uint8."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    order = list(ranges_m)
    fig, (ax_img, ax_map) = plt.subplots(1, 2, figsize=(13, 5.6), gridspec_kw={"width_ratios": [1.1, 1]})
    ax_img.imshow(rgb)
    R = R_level_cam_from_gravity(gravity_cam)
    for name, scan in scans.items():
        p = scan.points_level() @ R  # level -> camera: R^T p
        uv, z = camera.project(p)
        ok = np.isfinite(uv).all(axis=1) & (z > 0.05)
        ok &= (uv[:, 0] >= 0) & (uv[:, 0] < camera.width) & (uv[:, 1] >= 0) & (uv[:, 1] < camera.height)
        ax_img.scatter(uv[ok, 0], uv[ok, 1], s=2, color=source_colour(name, order), label=name)
    ax_img.set_xlim(0, camera.width)
    ax_img.set_ylim(camera.height, 0)
    ax_img.set_axis_off()
    if scans:
        ax_img.legend(loc="lower right", fontsize=8, markerscale=4)
    ax_img.set_title("image, lasers drawn where their plane meets the scene", fontsize=9)

    # top view: forward (+x) up, left (+y) to the left, as a robot's map
    x0, y0 = grid.origin_level_xy
    occ = np.ma.masked_equal(np.asarray(truth_grid, np.uint8)[:, ::-1], 0)  # columns flipped: +y (left) on the left
    ax_map.imshow(
        occ,
        cmap="Greys",
        vmin=0,
        vmax=1.6,
        origin="lower",
        interpolation="nearest",
        alpha=0.6,
        extent=(-(y0 + grid.cols * grid.cell_m), -y0, x0, x0 + grid.rows * grid.cell_m),
    )
    for name in order:
        r = np.asarray(ranges_m[name], np.float64)
        ok = np.isfinite(r)
        x, y = r[ok] * np.cos(bearings_rad[ok]), r[ok] * np.sin(bearings_rad[ok])
        ax_map.scatter(
            -y, x, s=3 if name != "ground_truth" else 5, color=source_colour(name, order), label=name, zorder=3
        )
    for b in fov_rad:
        ax_map.plot([0, -range_m * np.sin(b)], [0, range_m * np.cos(b)], color="0.4", lw=1, ls="--")
    finite = [np.nanmax(v) for v in ranges_m.values() if np.isfinite(v).any()]
    reach = min(range_m, max(finite) * 1.1 if finite else range_m)
    theta = np.linspace(-np.pi / 2, np.pi / 2, 181)
    for ring in range(1, int(np.ceil(reach)) + 1):
        ax_map.plot(-ring * np.sin(theta), ring * np.cos(theta), color="0.8", lw=0.6, zorder=0)
        ax_map.text(0.05, ring, f"{ring} m", fontsize=7, color="0.5", clip_on=True)
    ax_map.set_xlim(-reach, reach)
    ax_map.set_ylim(-0.2, reach)
    ax_map.set_aspect("equal")
    ax_map.plot([0], [0], marker="^", color="k", ms=8)
    ax_map.set_xlabel("<- left (+y)     metres     right (-y) ->")
    ax_map.set_ylabel("forward, level x (m)")
    ax_map.legend(loc="upper right", fontsize=8, markerscale=3)
    ax_map.set_title("obstacles in the band: nearest per bearing (dots), truth's cells (grey)", fontsize=9)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)

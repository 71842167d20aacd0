"""Several lasers, one reference: each scan's extrusion owns the height band nearest its plane.

The rule. Laser k's plane lies at level height z_k (the z of its origin in the level frame; the
camera centre is at 0, +z up). Laser k owns the heights nearer its plane than any other's: the
band between the heights halfway to its neighbours' planes (the lowest band reaches all the way
down, the highest all the way up). Within its band, the space in front of laser k's extruded
surface (in front as the camera sees it: before each ray meets it) is free. The combined
reference of a pixel is the camera depth where its ray first leaves that free space:

- on laser k's surface, where the ray meets it while inside band k, or
- on a halfway height, where the ray passes from a band in which it is still in front of that
  band's surface into one in which it is already behind its surface: a horizontal step, e.g. the
  top of a low box the 0.2 m laser sees and the 0.8 m laser sees past.

So the reference is the depth of one watertight surface in 3D (the bands' pieces of the
extrusions joined by horizontal steps at the halfway heights), not a per-pixel vote: a function
of each pixel's ray alone, hence the same reference at any image size, and the single laser's
own reference where only one laser is given. (The alternative rule "per pixel, the laser whose
plane is nearest the height of that laser's own hit point" leaves, at such a step, either the
near surface extended upwards or the far one extended down through the box; the step lies
between them. ``benchmarks/reference_combined.py`` measures both: on synthetic rooms with lasers at
0.2 and 0.8 m this rule beats each laser alone below 1 m and equals the 0.8 m laser above; the
per-pixel rule is about 1 % better overall, where furniture the upper laser sees reaches lower
than the halfway height, and worse than the upper laser above 1 m.)

Per pixel, with t the camera depth and u the level height gained per metre of depth along the
ray (``ray_rise``), the ray is inside band k for t in [a_k, b_k] and in front of surface k
for t < t_k (t_k the single laser's unclipped reference), so it leaves band k's free space at
max(a_k, t_k) if that is <= b_k; the combined depth is the least of these over k. The single
references go in unclipped (clipping first would lose where t_k lies against a band's edge);
the combination is clipped to the spec's depth limits as every reference is.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .camera import PinholeCamera, Size
from .gravity import ray_rise
from .reference import ReferenceSpec, as_float32_exact, render_reference_depth
from .scan import LaserScan, NoReturnsError, filter_scan

__all__ = [
    "COMBINE_RULE",
    "band_edges_z",
    "combine_reference_depths",
    "CombinedReference",
    "combined_reference",
    "filtered_scans",
]

COMBINE_RULE = "height-bands: nearest plane owns the band; first exit from the bands' free space"
MIN_PLANE_GAP_M = 1e-3  # two lasers whose planes are closer than this are one plane twice


def band_edges_z(plane_z_m: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """((K,) lower, (K,) upper) level heights of the band each plane owns: halfway to the next
    plane below and above (-inf under the lowest plane, +inf over the highest), in the input's
    order. ValueError for planes that are not finite or lie within 1 mm of each other."""
    z = np.asarray(plane_z_m, dtype=np.float64).reshape(-1)
    if z.size == 0 or not np.isfinite(z).all():
        raise ValueError(f"plane heights must be finite, at least one, got {z.tolist()}")
    order = np.argsort(z, kind="stable")
    zs = z[order]
    if np.any(np.diff(zs) < MIN_PLANE_GAP_M):
        raise ValueError(
            f"laser planes at heights {np.round(zs, 4).tolist()} m: two lie within "
            f"{MIN_PLANE_GAP_M * 1000:g} mm of each other"
        )
    mids = 0.5 * (zs[1:] + zs[:-1])
    lo, hi = np.empty_like(z), np.empty_like(z)
    lo[order] = np.concatenate([[-np.inf], mids])
    hi[order] = np.concatenate([mids, [np.inf]])
    return lo, hi


def combine_reference_depths(depths_m: np.ndarray, plane_z_m: Sequence[float], rise: np.ndarray) -> np.ndarray:
    """(H, W) float64 combined depth from K single-laser references (see the module doc).

    depths_m: (K, H, W) camera-z depth of each laser's extruded surface, unclipped (+inf where a
    ray never meets it); plane_z_m: (K,) each laser plane's level height (camera at 0, +z up);
    rise: (H, W) level height gained per metre of depth along each pixel's ray (``ray_rise``). Out:
    +inf where the ray never leaves the free space. Pure; any K >= 1 (K = 1 returns depths_m[0])."""
    t = np.asarray(depths_m, dtype=np.float64)
    u = np.asarray(rise, dtype=np.float64)
    if t.ndim != 3 or t.shape[1:] != u.shape:
        raise ValueError(f"depths_m must be (K, H, W) with (H, W) = rise's {u.shape}, got {t.shape}")
    lo, hi = band_edges_z(plane_z_m)
    if len(lo) != t.shape[0]:
        raise ValueError(f"{t.shape[0]} depth maps but {len(lo)} plane heights")
    if np.isnan(t).any():
        raise ValueError("depths_m holds NaN: give +inf where a ray never meets a surface")
    with np.errstate(divide="ignore", invalid="ignore"):
        best = np.full(u.shape, np.inf)
        for k in range(len(lo)):
            if np.isinf(lo[k]) and np.isinf(hi[k]):  # one laser: it owns every height
                np.minimum(best, t[k], out=best)
                continue
            # the depths at which the ray's height t * u crosses the band's edges (on the horizon,
            # u = 0: +-inf, so the band holds the ray all along or never), in depth order
            e_lo, e_hi = lo[k] / u, hi[k] / u
            enter = np.maximum(np.fmin(e_lo, e_hi), 0.0)  # the ray starts at the camera
            leave_band = np.fmax(e_lo, e_hi)
            leave = np.maximum(enter, t[k])
            np.minimum(best, np.where(leave <= leave_band, leave, np.inf), out=best)
    return best


@dataclass(frozen=True)
class CombinedReference:
    """The combined reference of a sample: (H, W) float32 metres at full resolution (None where
    not asked for) and at each requested size, with the level heights (camera at 0, +z up) of
    the laser planes it was made from."""

    full: np.ndarray | None
    resized: dict[Size, np.ndarray] = field(default_factory=dict)
    plane_z_m: tuple[float, ...] = ()


def filtered_scans(spec: ReferenceSpec, scans: Sequence[LaserScan]) -> list[LaserScan]:
    """Each scan as ``spec.make`` filters it (rounded to float32 as stored, median filter +
    interpolation), leaving out the scans with no return. NoReturnsError if none has one."""
    out = []
    for scan in scans:
        try:
            out.append(filter_scan(as_float32_exact(scan), spec.median_window))
        except NoReturnsError:
            continue
    if not out:
        raise NoReturnsError(f"none of the {len(scans)} laser scans has a return: no reference can be made")
    return out


def combined_reference(
    spec: ReferenceSpec,
    scans_filtered: Sequence[LaserScan],
    camera: PinholeCamera,
    R_level_cam: np.ndarray,
    sizes: tuple[Size, ...] = (),
    full: bool = True,
) -> CombinedReference:
    """One reference from several filtered scans (see the module doc), rendered at the camera's
    own size (unless ``full`` is False) and at each of ``sizes`` (camera.resize), then clipped to
    the spec's depth limits as every reference is. Each scan's plane is its origin's level z.
    With one scan it equals ``spec.render`` of that scan bit for bit."""
    if not scans_filtered:
        raise ValueError("combined_reference needs at least one filtered scan")
    plane_z = [float(np.asarray(s.origin_level, np.float64)[2]) for s in scans_filtered]
    band_edges_z(plane_z)  # refuses coinciding planes before any rendering

    def render(cam: PinholeCamera) -> np.ndarray:
        singles = np.stack([render_reference_depth(s, cam, R_level_cam, 0.0, np.inf) for s in scans_filtered])
        depth = combine_reference_depths(singles, plane_z, ray_rise(cam, R_level_cam)).astype(np.float32)
        return np.clip(depth, np.float32(spec.min_depth_m), np.float32(spec.max_depth_m))

    return CombinedReference(
        render(camera) if full else None, {s: render(camera.resize(s)) for s in sizes}, tuple(plane_z)
    )

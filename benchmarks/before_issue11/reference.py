"""Reference depth: a scan extruded along gravity, rendered exactly into a camera.

The filtered scan is a polyline in the horizontal plane (beam end points joined in beam order).
Extruded along gravity it becomes a vertical surface of infinite height; each pixel's viewing
ray meets it where the ray's horizontal projection meets the polyline, so the depth has a closed
form per pixel. Beyond the scan's angular span the nearest edge beam's range is held (an arc).
"""

from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from laserline.geometry.camera import PinholeCamera, Size
from laserline.geometry.scan import LaserScan, SensorModel, filter_scan, simulate_scan_from_depth

__all__ = ["render_reference_depth", "ReferenceSpec", "ReferenceMaps", "as_float32_exact"]


def as_float32_exact(scan: LaserScan) -> LaserScan:
    """The scan with ranges and origin rounded to float32, as the records store them.

    Every reference is made from the stored (float32) scan, so that anyone who reads a record
    back (sweeps, predict from a scan file) makes the same reference bit for bit."""
    return replace(scan, ranges_m=np.asarray(scan.ranges_m, np.float32).astype(np.float64),
                   origin_level=np.asarray(scan.origin_level, np.float32).astype(np.float64))


@dataclass(frozen=True)
class ReferenceMaps:
    """One laser's part of a sample: the raw scan (NaN = no return), the filtered scan, and the
    reference depth (H, W) float32 metres at full resolution (None where not asked for) and at
    each requested size."""

    scan: LaserScan
    scan_filtered: LaserScan
    full: np.ndarray | None
    resized: dict[Size, np.ndarray] = field(default_factory=dict)


@dataclass(frozen=True)
class ReferenceSpec:
    """The one recipe scan -> filtered scan -> reference maps (DESIGN.md section 1).

    sensor: the simulated laser's model (NYU), or None where the scan is a real laser's (KITTI,
    robot bags). median_window: the median filter along the beams (odd). min_depth_m,
    max_depth_m: the reference is clipped to them. seed: with the frame id and the laser height,
    the seed of the sensor's noise (``noise_rng``), so a frame's scan at a height is one draw
    wherever it is simulated. The spec is written into every manifest and checkpoint
    (``to_dict``) and replayed from there (``from_dict``).
    """

    sensor: SensorModel | None = None
    median_window: int = 5
    min_depth_m: float = 0.1
    max_depth_m: float = 10.0
    seed: int = 0

    def __post_init__(self) -> None:
        if int(self.median_window) != self.median_window or self.median_window < 1 or self.median_window % 2 == 0:
            raise ValueError(f"median_window must be an odd whole number >= 1, got {self.median_window}")
        if int(self.seed) != self.seed or self.seed < 0:
            raise ValueError(f"--seed must be a whole number >= 0, got {self.seed}")
        if not (np.isfinite(self.min_depth_m) and np.isfinite(self.max_depth_m) and 0 < self.min_depth_m < self.max_depth_m):
            raise ValueError(f"depth limits must satisfy 0 < min < max, got {self.min_depth_m}..{self.max_depth_m} m")

    # -- the recipe ---------------------------------------------------------------------------
    def noise_rng(self, frame_id: str, height_m: float) -> np.random.Generator:
        """The sensor noise's generator for one frame at one laser height: seeded by (seed,
        the frame id's sha256, the height in millimetres)."""
        frame_key = int.from_bytes(hashlib.sha256(str(frame_id).encode()).digest()[:8], "little")
        return np.random.default_rng([int(self.seed), frame_key, int(round(float(height_m) * 1000))])

    def simulate(self, points_level: np.ndarray, valid: np.ndarray, camera_height_m: float, height_m: float,
                 frame_id: str) -> LaserScan:
        """The simulated laser at ``height_m`` above the floor (see scan.simulate_scan_from_depth),
        with this spec's sensor and noise draw, rounded as the records store it."""
        if self.sensor is None:
            raise ValueError("this reference spec is for a real laser's scans (sensor None): nothing to simulate")
        scan = simulate_scan_from_depth(points_level, valid, camera_height_m, height_m, self.sensor,
                                        self.noise_rng(frame_id, height_m))
        return as_float32_exact(scan)

    def make(self, scan: LaserScan, camera: PinholeCamera, R_level_cam: np.ndarray,
             sizes: tuple[Size, ...] = (), full: bool = True) -> ReferenceMaps:
        """Filter ``scan`` (median + interpolation) and render the reference at the camera's own
        size (unless ``full`` is False: ``ReferenceMaps.full`` is then None) and at each of
        ``sizes``. Raises scan.NoReturnsError when the scan has no return."""
        stored = as_float32_exact(scan)
        filtered = filter_scan(stored, self.median_window)
        full = self.render(filtered, camera, R_level_cam) if full else None
        resized = {size: self.render(filtered, camera.resize(size), R_level_cam) for size in sizes}
        return ReferenceMaps(stored, filtered, full, resized)

    def simulate_lasers(self, depth_m: np.ndarray, camera: PinholeCamera, gravity_cam: np.ndarray,
                        camera_height_m: float, frame_id: str, heights_m: tuple[float, ...],
                        sizes: tuple[Size, ...] = (), timings_s: dict | None = None,
                        full: bool = True) -> list[ReferenceMaps | None]:
        """The simulated laser at each height above the floor, filtered and rendered: one
        ReferenceMaps per height, None where its plane meets nothing.

        A function of what the records store: depth (float32), K, gravity and camera height
        are taken as float32, as stored, so prep, ``sweep --mount-laser`` and anyone replaying a
        record get the same maps bit for bit. Points without depth (0) are left out. With
        ``timings_s``, the seconds spent are added to its "scan" and "render" entries."""
        import time

        from .gravity import R_level_cam_from_gravity, back_project_level
        from .scan import NoReturnsError

        depth = np.asarray(depth_m, np.float32)
        cam = camera.as_float32()
        R = R_level_cam_from_gravity(np.asarray(gravity_cam, np.float32).astype(np.float64))
        height = float(np.float32(camera_height_m))
        points = back_project_level(depth, cam, R)
        out: list[ReferenceMaps | None] = []
        spent = {"scan": 0.0, "render": 0.0}
        for h in heights_m:
            t0 = time.perf_counter()
            scan = self.simulate(points, depth > 0, height, float(h), frame_id)
            t1 = time.perf_counter()
            try:
                out.append(self.make(scan, cam, R, sizes, full))
            except NoReturnsError:
                out.append(None)
            spent["scan"] += t1 - t0
            spent["render"] += time.perf_counter() - t1
        if timings_s is not None:
            for k, v in spent.items():
                timings_s[k] = timings_s.get(k, 0.0) + v
        return out

    def render(self, scan_filtered: LaserScan, camera: PinholeCamera, R_level_cam: np.ndarray) -> np.ndarray:
        """(H, W) float32 reference of an already filtered scan, clipped to the spec's limits."""
        return render_reference_depth(scan_filtered, camera, R_level_cam, self.min_depth_m, self.max_depth_m)

    # -- where it is written ------------------------------------------------------------------
    def to_dict(self) -> dict:
        d = asdict(self)
        d["sensor"] = None if self.sensor is None else asdict(self.sensor)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "ReferenceSpec":
        """The spec a manifest or checkpoint holds; ValueError naming what is wrong."""
        try:
            sensor = None if d.get("sensor") is None else SensorModel(**d["sensor"])
            return cls(sensor, int(d["median_window"]), float(d["min_depth_m"]), float(d["max_depth_m"]), int(d["seed"]))
        except (KeyError, TypeError) as exc:
            raise ValueError(f"not a reference spec ({exc}): {d!r}") from exc


def render_reference_depth(
    scan: LaserScan,
    camera: PinholeCamera,
    R_level_cam: np.ndarray,
    min_depth_m: float = 0.1,
    max_depth_m: float = 10.0,
) -> np.ndarray:
    """(H, W) float32 camera-z depth of the extruded scan surface, clipped to [min, max] depth.

    scan: filtered (no NaN) scan. Where its origin lies on the camera's vertical axis (origin
    x, y = 0, NYU's simulated laser) each pixel's beam pair follows from its bearing; otherwise
    (KITTI's Velodyne, 0.27 m behind the camera) each pixel takes the nearest of the chords
    whose bearing interval seen from the camera holds its own (see _render_off_axis). Every
    pixel gets a value: rays that never reach the surface (straight up or down) get max_depth_m.
    """
    r = np.asarray(scan.ranges_m, dtype=np.float64)
    if not np.isfinite(r).all():
        raise ValueError("render_reference_depth needs a filtered scan without NaN (see filter_scan)")
    if np.any(r <= 0):
        raise ValueError("scan ranges must be positive")
    origin = np.asarray(scan.origin_level, dtype=np.float64)
    R = np.asarray(R_level_cam, dtype=np.float64)
    if np.hypot(origin[0], origin[1]) > 1e-9:
        return _render_off_axis(scan, camera, R, min_depth_m, max_depth_m)
    # Per-pixel work is float32: a bearing off by ~1e-7 rad only picks the neighbouring chord
    # at a beam's end point, where both chords meet, and the depth ratio is good to ~1e-7
    # relative (1 um at 10 m); the tests hold it to the ray cast within 1 mm.
    dx, dy = _level_rays_xy(camera, R, np.float32)
    theta0, inc, n = scan.angle_min_rad, scan.angle_increment_rad, len(r)

    # Chord k joins beam end points P_k and P_k+1. A ray t * d (camera z = 1, so t is the depth)
    # meets its line where cross(P_k, P_k+1) = t cross(d, P_k+1 - P_k): per chord one constant
    # and one edge vector, per pixel one ratio.
    theta = theta0 + inc * np.arange(n)
    P = np.stack([r * np.cos(theta), r * np.sin(theta)], axis=-1)
    Q = np.roll(P, -1, axis=0)  # the next end point (wrapping, used by full-circle scans)
    chord_c = (P[:, 0] * Q[:, 1] - P[:, 1] * Q[:, 0]).astype(np.float32)
    chord_ex, chord_ey = (Q[:, 0] - P[:, 0]).astype(np.float32), (Q[:, 1] - P[:, 1]).astype(np.float32)

    f = (np.arctan2(dy, dx) - np.float32(theta0)) * np.float32(1.0 / inc)
    if scan.full_circle:
        i = np.floor(f).astype(np.intp) % n
        outside = None
    else:
        i = np.clip(f, 0, max(n - 2, 0)).astype(np.intp)  # truncation = floor on the clipped range
        outside = (f < 0) | (f > n - 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = chord_c[i] / (dx * chord_ey[i] - dy * chord_ex[i])
        if outside is not None and outside.any():
            # beyond the span: the edge beam's range held, an arc around the laser
            edge_r = np.where(f[outside] < 0, r[0], r[-1])
            depth[outside] = edge_r / np.hypot(dx[outside], dy[outside])
    depth[~(depth > 0) | ~np.isfinite(depth)] = max_depth_m  # rays that never reach the surface
    return np.clip(depth, np.float32(min_depth_m), np.float32(max_depth_m))


def _level_rays_xy(camera: PinholeCamera, R: np.ndarray, dtype=np.float64) -> tuple[np.ndarray, np.ndarray]:
    """(H, W) level-frame x and y of each pixel's ray (camera z = 1): linear in the pixel's
    x = (u - cx)/fx and y = (v - cy)/fy, so two broadcasts instead of a matrix product each."""
    x, y = camera.normalized_coordinates()
    dx = (R[0, 0] * x).astype(dtype)[None, :] + (R[0, 1] * y + R[0, 2]).astype(dtype)[:, None]
    dy = (R[1, 0] * x).astype(dtype)[None, :] + (R[1, 1] * y + R[1, 2]).astype(dtype)[:, None]
    return dx, dy


def _render_off_axis(
    scan: LaserScan, camera: PinholeCamera, R: np.ndarray, min_depth_m: float, max_depth_m: float
) -> np.ndarray:
    """Exact render for a laser origin O off the camera's axis (float64 throughout).

    The polyline P_k = O + r_k (cos t_k, sin t_k) is seen from the camera at the level-frame
    origin. A ray t * d (camera z = 1, so t is the depth) meets chord P_k -> P_k+1 at
    t = cross(P_k, e_k) / cross(d, e_k), inside it when s = cross(P_k, d) / cross(d, e_k) is in
    [0, 1]. Chords are binned by the bearing interval they cover as seen from the camera; each
    pixel tries the chords of its bin and keeps the nearest hit. Bearings (around O) beyond a
    partial scan's span meet the arc of the edge beam's range around O.
    """
    r = np.asarray(scan.ranges_m, dtype=np.float64)
    O = np.asarray(scan.origin_level, dtype=np.float64)[:2]
    n = len(r)
    theta = scan.angle_min_rad + scan.angle_increment_rad * np.arange(n)
    P = O + np.stack([r * np.cos(theta), r * np.sin(theta)], axis=-1)
    if scan.full_circle:
        A, B = P, np.roll(P, -1, axis=0)
    else:
        A, B = P[:-1], P[1:]
    E = B - A
    a = np.arctan2(A[:, 1], A[:, 0])
    b = np.arctan2(B[:, 1], B[:, 0])
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    wrap = hi - lo > np.pi  # the chord crosses bearing +-pi behind the camera
    lo, hi = np.where(wrap, hi, lo), np.where(wrap, lo + 2 * np.pi, hi)

    bins = max(1024, 8 * n)  # fine bins: few chords per bin
    width = 2 * np.pi / bins
    k0 = np.floor((lo + np.pi) / width).astype(np.int64)
    k1 = np.floor((hi + np.pi) / width).astype(np.int64)
    counts = k1 - k0 + 1
    chord = np.repeat(np.arange(len(A)), counts)
    binned = (np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts) + np.repeat(k0, counts)) % bins
    order = np.argsort(binned, kind="stable")
    chord, binned = chord[order], binned[order]
    per_bin = np.bincount(binned, minlength=bins)
    slots = int(per_bin.max()) if len(per_bin) else 0
    table = np.full((bins, max(slots, 1)), -1, np.int64)
    rank = np.arange(len(binned)) - np.repeat(np.cumsum(per_bin) - per_bin, per_bin)
    table[binned, rank] = chord

    dx, dy = _level_rays_xy(camera, R)
    pixel_bin = (np.floor((np.arctan2(dy, dx) + np.pi) / width).astype(np.int64)) % bins
    best = np.full(dx.shape, np.inf)
    fdx, fdy, fbin, fbest = dx.ravel(), dy.ravel(), pixel_bin.ravel(), best.ravel()
    count = per_bin[fbin]
    idx = np.flatnonzero(count > 0)
    for slot in range(table.shape[1]):
        if slot:  # only the pixels whose bin has a chord in this slot (~1.9 chords a pixel in all)
            idx = idx[count[idx] > slot]
        c = table[fbin[idx], slot]
        px, py = fdx[idx], fdy[idx]
        ax, ay, ex, ey = A[c, 0], A[c, 1], E[c, 0], E[c, 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            den = px * ey - py * ex
            t = (ax * ey - ay * ex) / den
            s = (ax * py - ay * px) / den
        ok = (t > 0) & (s >= -1e-9) & (s <= 1 + 1e-9) & (t < fbest[idx])
        fbest[idx[ok]] = t[ok]
    best = fbest.reshape(dx.shape)

    if not scan.full_circle:
        # The edge arcs |t d - O| = r_edge (far root: the camera is inside the circle), for the
        # pixels no chord covers: their bearing around O lies beyond the scan's span.
        th_lo, th_hi = theta[0], theta[-1]
        idx = np.flatnonzero(~np.isfinite(fbest))
        px, py = fdx[idx], fdy[idx]
        for r_edge, beyond in ((r[0], _angle_before), (r[-1], _angle_after)):
            dd = px * px + py * py
            dO = px * O[0] + py * O[1]
            disc = dO * dO - dd * (O @ O - r_edge * r_edge)
            with np.errstate(invalid="ignore", divide="ignore"):
                t = (dO + np.sqrt(disc)) / dd
            ok = (disc >= 0) & (t > 0) & beyond(np.arctan2(t * py - O[1], t * px - O[0]), th_lo, th_hi)
            ok &= t < fbest[idx]
            fbest[idx[ok]] = t[ok]
        best = fbest.reshape(dx.shape)
    best[~np.isfinite(best)] = max_depth_m
    return np.clip(best, min_depth_m, max_depth_m).astype(np.float32)


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _angle_before(phi: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Bearings outside [lo, hi] nearer the lo edge (measured the short way round)."""
    mid = 0.5 * (lo + hi)
    rel = _wrap(phi - mid)
    return rel < (lo - mid)


def _angle_after(phi: np.ndarray, lo: float, hi: float) -> np.ndarray:
    mid = 0.5 * (lo + hi)
    rel = _wrap(phi - mid)
    return rel > (hi - mid)

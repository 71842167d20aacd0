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

from .camera import PinholeCamera, Size
from .scan import LaserScan, SensorModel, filter_scan, simulate_scan_from_depth
from .scratch import scratch

__all__ = ["render_reference_depth", "ReferenceSpec", "ReferenceMaps", "as_float32_exact"]


def as_float32_exact(scan: LaserScan) -> LaserScan:
    """The scan with ranges and origin rounded to float32, as the records store them.

    Every reference is made from the stored (float32) scan, so that anyone who reads a record
    back (sweeps, predict from a scan file) makes the same reference bit for bit."""
    return replace(
        scan,
        ranges_m=np.asarray(scan.ranges_m, np.float32).astype(np.float64),
        origin_level=np.asarray(scan.origin_level, np.float32).astype(np.float64),
    )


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
        if not (
            np.isfinite(self.min_depth_m) and np.isfinite(self.max_depth_m) and 0 < self.min_depth_m < self.max_depth_m
        ):
            raise ValueError(f"depth limits must satisfy 0 < min < max, got {self.min_depth_m}..{self.max_depth_m} m")

    # -- the recipe ---------------------------------------------------------------------------
    def noise_rng(self, frame_id: str, height_m: float) -> np.random.Generator:
        """The sensor noise's generator for one frame at one laser height: seeded by (seed,
        the frame id's sha256, the height in millimetres)."""
        frame_key = int.from_bytes(hashlib.sha256(str(frame_id).encode()).digest()[:8], "little")
        return np.random.default_rng([int(self.seed), frame_key, int(round(float(height_m) * 1000))])

    def simulate(
        self, points_level: np.ndarray, valid: np.ndarray, camera_height_m: float, height_m: float, frame_id: str
    ) -> LaserScan:
        """The simulated laser at ``height_m`` above the floor (see scan.simulate_scan_from_depth),
        with this spec's sensor and noise draw, rounded as the records store it."""
        if self.sensor is None:
            raise ValueError("this reference spec is for a real laser's scans (sensor None): nothing to simulate")
        scan = simulate_scan_from_depth(
            points_level, valid, camera_height_m, height_m, self.sensor, self.noise_rng(frame_id, height_m)
        )
        return as_float32_exact(scan)

    def make(
        self,
        scan: LaserScan,
        camera: PinholeCamera,
        R_level_cam: np.ndarray,
        sizes: tuple[Size, ...] = (),
        full: bool = True,
    ) -> ReferenceMaps:
        """Filter ``scan`` (median + interpolation) and render the reference at the camera's own
        size (unless ``full`` is False: ``ReferenceMaps.full`` is then None) and at each of
        ``sizes``. Raises scan.NoReturnsError when the scan has no return."""
        stored = as_float32_exact(scan)
        filtered = filter_scan(stored, self.median_window)
        full = self.render(filtered, camera, R_level_cam) if full else None
        resized = {size: self.render(filtered, camera.resize(size), R_level_cam) for size in sizes}
        return ReferenceMaps(stored, filtered, full, resized)

    def make_or_skip(
        self,
        frame_id: str,
        scan: LaserScan,
        camera: PinholeCamera,
        R_level_cam: np.ndarray,
        sizes: tuple[Size, ...] = (),
        full: bool = True,
    ) -> ReferenceMaps:
        """``make`` of a real laser's scan (KITTI's Velodyne ring, a robot's LaserScan) at the camera's
        size (float32, as stored; not where ``full`` is False) and ``sizes``; a scan without a return
        skips its frame (FrameError ``no_scan_returns``, the job lists it)."""
        from ..errors import FrameError
        from ..quality import SkipReason
        from .scan import NoReturnsError

        try:
            return self.make(scan, camera.as_float32(), R_level_cam, tuple(sizes), full)
        except NoReturnsError as exc:
            raise FrameError(frame_id, SkipReason.NO_SCAN_RETURNS, str(exc)) from exc

    def simulate_lasers(
        self,
        depth_m: np.ndarray,
        camera: PinholeCamera,
        gravity_cam: np.ndarray,
        camera_height_m: float,
        frame_id: str,
        heights_m: tuple[float, ...],
        sizes: tuple[Size, ...] = (),
        timings_s: dict | None = None,
        full: bool = True,
    ) -> list[ReferenceMaps | None]:
        """The simulated laser at each height above the floor, filtered and rendered: one
        ReferenceMaps per height, None where its plane meets nothing.

        A function of what the records store: depth (float32), K, gravity and camera height
        are taken as float32, as stored, so prep, ``sweep --mount-laser`` and anyone replaying a
        record get the same maps bit for bit. Points without depth (0) are left out. With
        ``timings_s``, the seconds spent are added to its "scan" and "render" entries."""
        import time

        from .gravity import LevelPoints, R_level_cam_from_gravity
        from .scan import NoReturnsError

        depth = np.asarray(depth_m, np.float32)
        cam = camera.as_float32()
        R = R_level_cam_from_gravity(np.asarray(gravity_cam, np.float32).astype(np.float64))
        height = float(np.float32(camera_height_m))
        t_points = time.perf_counter()
        points = LevelPoints.from_depth(depth, None, cam, R)  # heights of all pixels, points where the plane cuts
        out: list[ReferenceMaps | None] = []
        spent = {"scan": time.perf_counter() - t_points, "render": 0.0}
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
    def from_dict(cls, d: dict) -> ReferenceSpec:
        """The spec a manifest or checkpoint holds; ValueError naming what is wrong."""
        try:
            sensor = None if d.get("sensor") is None else SensorModel(**d["sensor"])
            return cls(
                sensor, int(d["median_window"]), float(d["min_depth_m"]), float(d["max_depth_m"]), int(d["seed"])
            )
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
    if not (np.isfinite(R).all() and np.isfinite(origin).all()):
        raise ValueError("R_level_cam and the scan's origin must be finite (NaN or inf: no gravity?)")
    intrinsics = np.array([camera.fx, camera.fy, camera.cx, camera.cy], np.float64)
    if not (np.isfinite(intrinsics).all() and camera.fx != 0 and camera.fy != 0):
        raise ValueError(f"the camera's fx, fy, cx, cy must be finite and fx, fy nonzero, got {intrinsics.tolist()}")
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

    phi = np.arctan2(dy, dx)
    if not scan.full_circle:  # bearings the short way round from the scan's middle (a 0 .. 2 pi scan's included)
        mid = theta0 + 0.5 * inc * (n - 1)
        phi = np.where(phi < np.float32(mid - np.pi), phi + np.float32(2 * np.pi), phi)
        phi = np.where(phi >= np.float32(mid + np.pi), phi - np.float32(2 * np.pi), phi)
    f = (phi - np.float32(theta0)) * np.float32(1.0 / inc)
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
    x = (u - cx)/fx and y = (v - cy)/fy, so two broadcasts instead of a matrix product each.
    This thread's scratch arrays (geometry.scratch): valid until the next call."""
    x, y = camera.normalized_coordinates()
    shape, name = (len(y), len(x)), np.dtype(dtype).name
    dx = np.add(
        (R[0, 0] * x).astype(dtype)[None, :],
        (R[0, 1] * y + R[0, 2]).astype(dtype)[:, None],
        out=scratch(f"reference.rays_x.{name}", shape, dtype),
    )
    dy = np.add(
        (R[1, 0] * x).astype(dtype)[None, :],
        (R[1, 1] * y + R[1, 2]).astype(dtype)[:, None],
        out=scratch(f"reference.rays_y.{name}", shape, dtype),
    )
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

    A chord that lies behind another over the whole part of a bin it covers is left out of that
    bin (see _prune_hidden): most bins then hold one chord covering all of it, whose pixels
    take its hit with no test, and only the rest try each of their bin's chords. Which bin (or
    side of a joint) a pixel falls in is found by rows where the view allows it (every ray
    within 85 deg of one horizontal direction: _ChordBins.nearest_hits_by_rows), else from
    each pixel's bearing (_ChordBins.nearest_hits): the same hits (the pixels within rounding of
    a bin's edge or a joint take the second way).
    """
    r = np.asarray(scan.ranges_m, dtype=np.float64)
    O = np.asarray(scan.origin_level, dtype=np.float64)[:2]
    theta = scan.angle_min_rad + scan.angle_increment_rad * np.arange(len(r))
    P = O + np.stack([r * np.cos(theta), r * np.sin(theta)], axis=-1)
    dx, dy = _level_rays_xy(camera, R)
    bearings = _view_bearings(dx, dy)
    view = _view_turns(bearings)
    global _last_chords
    key = (P.tobytes(), bool(scan.full_circle))
    last = _last_chords  # (one read: another thread may replace it)
    if last is not None and last[0] == key and _covers(last[1].view, view):  # the same scan again (another size)
        chords = last[1]
    else:
        chords = _ChordBins.of_polyline(P, scan.full_circle, view)
        _last_chords = (key, chords)
    fbest = None if bearings is None else chords.nearest_hits_by_rows(camera, R, dx, dy, bearings)
    if fbest is None:  # a view the row sweep does not take (see there): every pixel's bearing
        fbest = chords.nearest_hits(dx, dy)
    if not scan.full_circle:
        _edge_arc_hits(fbest, dx.ravel(), dy.ravel(), O, r[0], r[-1], theta[0], theta[-1])
    best = fbest.reshape(dx.shape)
    # no NaN can be left (a NaN hit never passes t > 0): clipping takes the rays that never
    # reach the surface (inf) to max_depth_m
    np.clip(best, min_depth_m, max_depth_m, out=best)
    return best.astype(np.float32)


# The chord bins of the last polyline rendered off the axis, (key, _ChordBins): a scan's reference
# at full size and at each of the sizes shares them (they depend on the scan and the view's
# bearings, in whole 32nds of a turn: each size of one camera has the same).
_last_chords: tuple | None = None

_TURN_PARTS = 32  # a view's bearings are rounded out to whole 32nds of a turn (11.25 deg)


def _view_bearings(dx: np.ndarray, dy: np.ndarray) -> tuple[float, float] | None:
    """(lowest, highest) bearing, rad, of an image's level rays (dx, dy) (H, W), unwrapped (the
    highest may pass pi); None where the rays do not all lie within 85 deg of one horizontal
    direction (a view of the sky or the floor, or one wider than 170 deg). The rays are an
    affine image of the pixel grid, so their bearings' range is the image corners'."""
    corners_x, corners_y = dx[[0, 0, -1, -1], [0, -1, 0, -1]], dy[[0, 0, -1, -1], [0, -1, 0, -1]]
    with np.errstate(divide="ignore", invalid="ignore"):
        norm = np.hypot(corners_x, corners_y)
        mx, my = np.sum(corners_x / norm), np.sum(corners_y / norm)
        m_norm = np.hypot(mx, my)
        mx, my = mx / m_norm, my / m_norm
        if not np.all((corners_x * mx + corners_y * my) / norm > np.cos(np.radians(85.0))):
            return None
    rel = np.arctan2(corners_y * mx - corners_x * my, corners_x * mx + corners_y * my)  # about the mean
    middle = float(np.arctan2(my, mx))
    return middle + float(rel.min()), middle + float(rel.max())


def _view_turns(bearings: tuple[float, float] | None) -> tuple[int, int] | None:
    """A view's bearings (_view_bearings) rounded out to whole 32nds of a turn: (lo, hi), the view
    from lo / 32 to hi / 32 turns; None stays None (all bearings)."""
    if bearings is None:
        return None
    part = 2 * np.pi / _TURN_PARTS
    return int(np.floor(bearings[0] / part)), int(np.ceil(bearings[1] / part))


def _covers(have: tuple[int, int] | None, need: tuple[int, int] | None) -> bool:
    """Whether chord bins built for view ``have`` (None: all bearings) serve view ``need``."""
    if have is None:
        return True
    if need is None:
        return False
    shift = _TURN_PARTS * round((have[0] - need[0]) / _TURN_PARTS)  # the same bearings a turn apart
    return have[0] <= need[0] + shift and need[1] + shift <= have[1]


@dataclass(frozen=True)
class _ChordBins:
    """The chords A -> A + E of a polyline seen from the level frame's origin, binned by camera
    bearing: ``table`` (bins, slots) chord indices (-1 = empty slot), ``per_bin`` counts, the
    bins one chord covers alone (``simple_bin``) and the bins split at a joint (_split_bins).
    ``view``: the bearings (_view_turns) whose bins are filled, None for all; the bins beyond
    are left empty (no pixel of the view falls in them)."""

    A: np.ndarray
    E: np.ndarray
    width: float
    table: np.ndarray
    per_bin: np.ndarray
    simple_bin: np.ndarray
    split_bin: np.ndarray
    split_bearing: np.ndarray
    below: np.ndarray
    above: np.ndarray
    view: tuple[int, int] | None = None

    @classmethod
    def of_polyline(cls, P: np.ndarray, full_circle: bool, view: tuple[int, int] | None = None) -> _ChordBins:
        if full_circle:
            A, B = P, np.roll(P, -1, axis=0)
        else:
            A, B = P[:-1], P[1:]
        E = B - A
        a = np.arctan2(A[:, 1], A[:, 0])
        b = np.arctan2(B[:, 1], B[:, 0])
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        wrap = hi - lo > np.pi  # the chord crosses bearing +-pi behind the camera
        lo, hi = np.where(wrap, hi, lo), np.where(wrap, lo + 2 * np.pi, hi)

        bins = max(1024, 8 * len(P))  # fine bins: few chords per bin
        width = 2 * np.pi / bins
        k0 = np.floor((lo + np.pi) / width).astype(np.int64)
        k1 = np.floor((hi + np.pi) / width).astype(np.int64)
        chords = np.arange(len(A))
        first, span = 0, bins  # the bins filled: first .. first + span - 1, modulo the bin count
        if view is not None:  # the view's bins, two bins' margin each side (a bin's every chord, as for all)
            first = int(np.floor((view[0] * 2 * np.pi / _TURN_PARTS + np.pi) / width)) - 2
            span = min(bins, int(np.floor((view[1] * 2 * np.pi / _TURN_PARTS + np.pi) / width)) + 3 - first)
            if span < bins:  # the chords with a bin there (k0 in 0 .. bins, k1 - k0 below 2 bins)
                start = first + bins * np.arange(-3, 3)[:, None]
                chords = np.flatnonzero(np.any((k0 < start + span) & (k1 >= start), axis=0))
        counts = k1[chords] - k0[chords] + 1
        chord = np.repeat(chords, counts)
        unwrapped = (
            np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts) + np.repeat(k0[chords], counts)
        )
        if span < bins:
            inside = (unwrapped - first) % bins < span
            chord, unwrapped = chord[inside], unwrapped[inside]
        keep, full = _prune_hidden(A, E, lo, hi, chord, unwrapped, width)
        chord, unwrapped, full = chord[keep], unwrapped[keep], full[keep]
        binned = unwrapped % bins
        order = np.argsort(binned, kind="stable")
        chord, binned, full = chord[order], binned[order], full[order]
        per_bin = np.bincount(binned, minlength=bins)
        slots = int(per_bin.max()) if len(per_bin) else 0
        table = np.full((bins, max(slots, 1)), -1, np.int64)
        rank = np.arange(len(binned)) - np.repeat(np.cumsum(per_bin) - per_bin, per_bin)
        table[binned, rank] = chord
        simple_bin = np.zeros(bins, bool)  # one chord, covering the whole bin
        simple_bin[binned[full & (per_bin[binned] == 1)]] = True
        split = _split_bins(A, B, a, b, wrap, table, per_bin, width)
        return cls(A, E, width, table, per_bin, simple_bin, *split, view=view)

    def visible_pieces(self, k_lo: int, k_hi: int) -> tuple[np.ndarray, np.ndarray]:
        """The chord each pixel of bins k_lo .. k_hi (unwrapped: taken modulo the bin count, so
        the run may cross bearing +-pi) takes, as bearing-ordered pieces: (start bearings (P+1,)
        rad, increasing; chords (P,)): piece i holds bearings [start_i, start_i+1) and chord i,
        or -1 where its pixels must try each chord of their bin. A simple bin is one piece, a
        split bin two (below and above its joint); neighbours of one chord are merged."""
        bins = len(self.per_bin)
        k = np.arange(k_lo, k_hi + 1)
        km = k % bins
        simple, split = self.simple_bin[km], self.split_bin[km]
        below = np.where(simple, self.table[km, 0], np.where(split, self.below[km], -1))
        above = np.where(split, self.above[km], -2)  # -2: no second piece
        starts = np.stack([k * self.width - np.pi, self.split_bearing[km] + 2 * np.pi * (k // bins)], 1).ravel()
        chords = np.stack([below, above], 1).ravel()
        keep = chords != -2
        starts, chords = starts[keep], chords[keep]
        new = np.r_[True, chords[1:] != chords[:-1]]
        return np.r_[starts[new], (k_hi + 1) * self.width - np.pi], chords[new]

    def nearest_hits_by_rows(
        self, camera: PinholeCamera, R: np.ndarray, dx: np.ndarray, dy: np.ndarray, bearings: tuple[float, float]
    ) -> np.ndarray | None:
        """``nearest_hits`` by rows: the same answer, without a bearing per pixel; None where the
        view is not one it takes (then ``nearest_hits``). This thread's scratch array.
        bearings: the view's (_view_bearings, not None: every ray within 85 deg of one horizontal
        direction, never straight up or down), whose bins these chord bins must fill.

        Each row's pixels fall into runs, one per piece (visible_pieces) of the view's bins
        (_row_runs). A pixel takes its piece's chord's hit, computed as ``nearest_hits``
        computes it; the pixels of pieces without a single chord (and of the runs before the
        first piece and after the last), and those within 1e-4 pixel of a piece's start, go to
        ``nearest_hits``: where a pixel's bin is a matter of rounding, its bearing decides."""
        k_lo = int(np.floor((bearings[0] + np.pi) / self.width)) - 1  # one bin's margin each side
        k_hi = int(np.floor((bearings[1] + np.pi) / self.width)) + 1
        starts, chords = self.visible_pieces(k_lo, k_hi)
        dummy = len(self.A)  # the pixels no single chord holds: a chord of zeros (hit NaN), then tried
        runs = _row_runs(camera, R, dx, dy, starts, np.r_[dummy, np.where(chords < 0, dummy, chords), dummy], dummy)
        if runs is None:
            return None
        pixel_chord, run_chords = runs
        # per pixel, as nearest_hits computes a simple bin's hit: cross(A, E) / (dx ey - dy ex)
        A, E = self.A, self.E
        ey, ex = np.r_[E[:, 1], 0.0], np.r_[E[:, 0], 0.0]
        cross = np.r_[A[:, 0] * E[:, 1] - A[:, 1] * E[:, 0], 0.0]
        fdx, fdy = dx.ravel(), dy.ravel()
        n = len(fdx)
        with np.errstate(divide="ignore", invalid="ignore"):
            den = np.take(ey, pixel_chord, out=scratch("reference.rows.den", n), mode="clip")
            den *= fdx
            fbest = np.take(ex, pixel_chord, out=scratch("reference.rows.best", n), mode="clip")
            fbest *= fdy
            np.subtract(den, fbest, out=den)
            np.take(cross, pixel_chord, out=fbest, mode="clip")
            fbest /= den
            mask = scratch("reference.rows.mask", n, bool)
            fbest[np.logical_not(np.greater(fbest, 0, out=mask), out=mask)] = np.inf
        if (run_chords == dummy).any():  # those pixels try each chord of their bin
            idx = np.flatnonzero(np.equal(pixel_chord, dummy, out=mask))
            fbest[idx] = self.nearest_hits(fdx[idx][None, :], fdy[idx][None, :])
        return fbest

    def nearest_hits(self, dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
        """(H*W,) float64 depth of each ray's nearest chord hit (inf where none), rays (dx, dy) (H, W).
        This thread's scratch array (geometry.scratch): valid until the next call."""
        A, E, table, per_bin = self.A, self.E, self.table, self.per_bin
        bins = len(per_bin)
        bearing = np.arctan2(dy, dx, out=scratch("reference.bearing", dx.shape))
        work = np.add(bearing, np.pi, out=scratch("reference.work", dx.shape))  # (temporaries reused in place)
        work /= self.width
        pixel_bin = scratch("reference.pixel_bin", dx.shape, np.int64)
        np.copyto(pixel_bin, work, casting="unsafe")  # >= 0: truncation is floor
        pixel_bin[pixel_bin >= bins] = 0  # bearing +pi is -pi
        fdx, fdy, fbin = dx.ravel(), dy.ravel(), pixel_bin.ravel()
        # (finite rays, which render_reference_depth checks, give every bin index in range, so
        # np.take's "clip" mode changes nothing; it lets take write into the reused arrays
        # directly, where "raise" buffers a fresh copy)
        with np.errstate(divide="ignore", invalid="ignore"):
            # every pixel first takes its bin's first chord, as if the bin were simple (the hit's s is
            # in [0, 1] there: the chord covers the bin); per-bin constants, then one ratio a pixel
            first = np.maximum(table[:, 0], 0)
            ax, ay, ex, ey = A[first, 0], A[first, 1], E[first, 0], E[first, 1]
            cross = ax * ey - ay * ex
            den = work.ravel()
            np.take(ey, fbin, out=den, mode="clip")
            den *= fdx
            fbest = np.take(ex, fbin, out=scratch("reference.best", fbin.shape), mode="clip")
            fbest *= fdy
            np.subtract(den, fbest, out=den)  # fdx ey - fdy ex
            np.take(cross, fbin, out=fbest, mode="clip")
            fbest /= den
            mask = scratch("reference.mask", fbin.shape, bool)
            fbest[np.logical_not(np.greater(fbest, 0, out=mask), out=mask)] = np.inf
            # a bin where the polyline turns from one chord to the next: the side of the joint's bearing
            sp = np.flatnonzero(np.take(self.split_bin, fbin, out=mask, mode="clip"))
            kb = fbin[sp]
            c = np.where(bearing.ravel()[sp] < self.split_bearing[kb], self.below[kb], self.above[kb])
            px, py = fdx[sp], fdy[sp]
            ax, ay, ex, ey = A[c, 0], A[c, 1], E[c, 0], E[c, 1]
            t = (ax * ey - ay * ex) / (px * ey - py * ex)
            fbest[sp] = np.where(t > 0, t, np.inf)
            tried = ~(self.simple_bin | self.split_bin)  # per bin: the others try each chord of their bin
            idx = np.flatnonzero(np.take(tried, fbin, out=mask, mode="clip"))
            fbest[idx] = np.inf
            count = per_bin[fbin[idx]]
            idx, count = idx[count > 0], count[count > 0]
            for slot in range(table.shape[1]):
                if slot:  # only the pixels whose bin has a chord in this slot
                    idx, count = idx[count > slot], count[count > slot]
                c = table[fbin[idx], slot]
                px, py = fdx[idx], fdy[idx]
                ax, ay, ex, ey = A[c, 0], A[c, 1], E[c, 0], E[c, 1]
                den = px * ey - py * ex
                t = (ax * ey - ay * ex) / den
                s = (ax * py - ay * px) / den
                ok = (t > 0) & (s >= -1e-9) & (s <= 1 + 1e-9) & (t < fbest[idx])
                fbest[idx[ok]] = t[ok]
        return fbest


def _row_runs(
    camera: PinholeCamera,
    R: np.ndarray,
    dx: np.ndarray,
    dy: np.ndarray,
    starts: np.ndarray,
    values: np.ndarray,
    unsure: int,
) -> tuple[np.ndarray, np.ndarray] | None:
    """Each pixel's value of the bearing interval it falls in: ((H*W,) int64 values, a scratch
    array; the values that some pixel takes), or None where the view is not one this takes.
    starts: (P+1,) increasing bearings, rad, within the view's (_view_bearings) and a bin or two
    beyond; values: (P+2,) int, of the intervals below the first start, between each two and
    above the last. A pixel within 1e-4 pixel of a start (a ray along a bin's edge or through a
    joint, as an axis-aligned camera's whole-number cx makes a column of them) takes ``unsure``:
    which side of the start its computed bearing lies on is rounding, and the caller's per-pixel
    bearing decides it as the bearings do.

    Along an image row the level ray is d(u) = (R00 x_u + c0, R10 x_u + c1): a line that never
    passes the camera's vertical (every ray is within 85 deg of one horizontal direction), so
    its bearing rises (or falls) with u in every row, and a pixel's bearing is below beta iff
    cross(n_beta, d(u)) < 0, linear in u: a row's pixels below each start, and with them its run
    of each interval, in closed form (H x P numbers where a bearing a pixel takes H x W)."""
    H, W = dx.shape
    _, y = camera.normalized_coordinates()
    cos_b, sin_b = np.cos(starts), np.sin(starts)
    slope = (cos_b * R[1, 0] - sin_b * R[0, 0]) / camera.fx  # cross(n_beta, d(u)) = slope (u - cx) + c_v(beta)
    if not np.all(slope != 0):
        return None
    falling = dx[:, 0] * dy[:, -1] - dy[:, 0] * dx[:, -1] < 0
    if not (falling == falling[0]).all():  # (only rows of one bearing, rounded either way)
        return None
    # the pixels below a start: u < u* where the slope is positive, u > u* where negative; with
    # v = u* there and (W - 1) - u* here, their count is ceil(v) clipped to 0 .. W
    rising = slope > 0
    g0, g1 = sin_b / slope, -cos_b / slope  # u* = cx + c0_v g0 + c1_v g1
    sign = np.where(rising, 1.0, -1.0)
    coefficients = np.stack([sign * g0, sign * g1, np.where(rising, camera.cx, (W - 1) - camera.cx)])
    zero, whole = np.zeros((3, 1)), np.array([[0.0], [0.0], [W]])  # columns that make 0 and W
    if falling[0]:  # the intervals from the highest down: a row's pixels above each start, from its left
        columns, values = [whole, coefficients[:, ::-1], zero], values[::-1]
    else:
        columns = [zero, coefficients, whole]
    n_runs = len(values)  # (temporaries of H x P in this thread's reused arrays: scratch)
    edges = np.matmul(
        np.stack([R[0, 1] * y + R[0, 2], R[1, 1] * y + R[1, 2], np.ones(H)], axis=1),
        np.concatenate(columns, axis=1),
        out=scratch("reference.rows.edges", (H, n_runs + 1)),
    )
    at_start = edges[:, 1:-1]  # u* (or (W - 1) - u*, where the slope is negative) of each start
    off = np.rint(at_start, out=scratch("reference.rows.off", at_start.shape))
    np.subtract(at_start, off, out=off)
    near = np.flatnonzero(np.less(np.abs(off, out=off), 1e-4, out=scratch("reference.rows.near", off.shape, bool)))
    if len(near):
        row, k = np.divmod(near, off.shape[1])
        u = np.rint(at_start[row, k]).astype(np.int64)  # (at_start is a view: no ravel's copy)
        u = np.where((rising[::-1] if falling[0] else rising)[k], u, (W - 1) - u)
        unsure_pixels = (row * W + u)[(u >= 0) & (u < W)]
    else:
        unsure_pixels = near
    np.ceil(edges, out=edges)
    np.clip(edges, 0, W, out=edges)
    if falling[0]:
        np.subtract(W, edges, out=edges)
    counts = np.subtract(edges[:, 1:], edges[:, :-1], out=scratch("reference.rows.counts", (H, n_runs)))
    if (counts < 0).any():  # the starts increase, but rounding may not say so
        np.maximum.accumulate(edges, axis=1, out=edges)
        np.subtract(edges[:, 1:], edges[:, :-1], out=counts)
    # a run's value from its first pixel on, as the sum of the changes from one run to the next
    # (an empty run starts where the next does: its change and the next one's add up there)
    first = scratch("reference.rows.first", counts.shape, np.int64)  # each run's first pixel
    np.add(edges[:, :-1], W * np.arange(H)[:, None], out=first, casting="unsafe")  # (whole numbers)
    value = scratch("reference.rows.value", counts.shape, np.int64)
    np.copyto(value, values)  # (every row's)
    flat = value.ravel()
    change = scratch("reference.rows.change", flat.shape, np.int64)
    change[0] = flat[0]
    np.subtract(flat[1:], flat[:-1], out=change[1:])
    pixel_value = scratch("reference.rows.pixel_value", H * W + 1, np.int64)  # (+1: the last row's end)
    pixel_value.fill(0)
    np.add.at(pixel_value, first.ravel(), change)
    held = np.greater(counts, 0, out=scratch("reference.rows.held", counts.shape, bool)).any(axis=0)
    pixel_value = np.cumsum(pixel_value[:-1], out=pixel_value[:-1])
    if len(unsure_pixels) == 0:
        return pixel_value, values[held]
    pixel_value[unsure_pixels] = unsure
    return pixel_value, np.r_[values[held], unsure]


def _edge_arc_hits(
    fbest: np.ndarray,
    fdx: np.ndarray,
    fdy: np.ndarray,
    O: np.ndarray,
    r_first: float,
    r_last: float,
    theta_first: float,
    theta_last: float,
) -> None:
    """In place: the pixels no chord covers (``fbest`` inf) meet the edge arcs |t d - O| = r_edge
    (far root: the camera is inside the circle) where their bearing around O lies beyond the
    partial scan's span, before its first beam or after its last."""
    idx = np.flatnonzero(~np.isfinite(fbest))
    px, py = fdx[idx], fdy[idx]
    for r_edge, beyond in ((r_first, _angle_before), (r_last, _angle_after)):
        dd = px * px + py * py
        dO = px * O[0] + py * O[1]
        disc = dO * dO - dd * (O @ O - r_edge * r_edge)
        with np.errstate(invalid="ignore", divide="ignore"):
            t = (dO + np.sqrt(disc)) / dd
        ok = (disc >= 0) & (t > 0) & beyond(np.arctan2(t * py - O[1], t * px - O[0]), theta_first, theta_last)
        ok &= t < fbest[idx]
        fbest[idx[ok]] = t[ok]


def _split_bins(
    A: np.ndarray,
    B: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    wrap: np.ndarray,
    table: np.ndarray,
    per_bin: np.ndarray,
    width: float,
) -> tuple[np.ndarray, ...]:
    """Bins whose two chords meet at a joint inside the bin, one on each side of it, together
    covering the bin: (split (bins,) bool, the joint's bearing, the chord below it, the chord
    above it; per bin). Their pixels take the chord on their side of the joint, whose hit is
    the one the per-pixel test would keep (at the joint itself both hits are the joint).
    a, b: camera bearings of the chords' ends A, B; wrap: chords across bearing +-pi (left out,
    as are the two bins at +-pi)."""
    bins = len(per_bin)
    split = np.zeros(bins, bool)
    joint = np.zeros(bins)
    below = np.zeros(bins, np.int64)
    above = np.zeros(bins, np.int64)
    k = np.flatnonzero(per_bin == 2)
    k = k[(k > 0) & (k < bins - 1)]
    if len(k) == 0 or table.shape[1] < 2:
        return split, joint, below, above
    c1, c2 = table[k, 0], table[k, 1]
    # order each pair so that the first chord's end B is the second's start A (the joint)
    swap = ~np.all(B[c1] == A[c2], axis=1)
    first, second = np.where(swap, c2, c1), np.where(swap, c1, c2)
    joined = np.all(B[first] == A[second], axis=1) & ~wrap[first] & ~wrap[second]
    beta = b[first]  # the joint's bearing (= a[second]: the same point)
    lo_end, hi_end = a[first], b[second]  # the far ends of the two chords
    b_lo, b_hi = k * width - np.pi, (k + 1) * width - np.pi
    rising = (lo_end < beta) & (hi_end > beta) & (lo_end <= b_lo) & (hi_end >= b_hi)
    falling = (lo_end > beta) & (hi_end < beta) & (lo_end >= b_hi) & (hi_end <= b_lo)
    ok = joined & (rising | falling)
    kk = k[ok]
    split[kk] = True
    joint[kk] = beta[ok]
    below[kk] = np.where(rising[ok], first[ok], second[ok])
    above[kk] = np.where(rising[ok], second[ok], first[ok])
    return split, joint, below, above


def _prune_hidden(
    A: np.ndarray, E: np.ndarray, lo: np.ndarray, hi: np.ndarray, chord: np.ndarray, unwrapped: np.ndarray, width: float
) -> tuple[np.ndarray, np.ndarray]:
    """Which (chord, bin) incidences a pixel of the bin may need: (keep, full) bool per incidence.

    Incidence i: chord ``chord[i]`` in bin ``unwrapped[i]`` (not yet taken modulo the bin count:
    the bin's bearings are [k w - pi, (k + 1) w - pi], in the chord's own unwrapped bearings
    lo..hi). ``full``: the chord covers the whole bin. The chords of one scan do not cross (each
    lies in its own sector around O), so in each bin one full-covering chord, the nearest at the
    bin's centre, is in front of every other full one; another chord is hidden behind it, and
    dropped, where it is farther at both ends of its own part of the bin (the difference of two
    chords' inverse ranges is a sinusoid of the bearing: over less than pi it cannot change sign
    twice), by a margin that leaves near ties to the per-pixel test."""
    b_lo = unwrapped * width - np.pi
    b_hi = b_lo + width
    full = (lo[chord] <= b_lo) & (hi[chord] >= b_hi)
    keep = np.ones(len(chord), bool)
    if not full.any():
        return keep, full

    def horizontal_range(c: np.ndarray, bearing: np.ndarray) -> np.ndarray:
        cross = A[c, 0] * E[c, 1] - A[c, 1] * E[c, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            return cross / (np.cos(bearing) * E[c, 1] - np.sin(bearing) * E[c, 0])

    # the front full chord of each bin: the nearest at its centre
    f = np.flatnonzero(full)
    centre = horizontal_range(chord[f], b_lo[f] + width / 2)
    centre = np.where(centre > 0, centre, np.inf)
    order = np.lexsort((centre, unwrapped[f]))
    f = f[order]
    first = np.r_[True, unwrapped[f][1:] != unwrapped[f][:-1]]
    front_bin, front_chord = unwrapped[f][first], chord[f][first]
    pos = np.searchsorted(front_bin, unwrapped)
    has = (pos < len(front_bin)) & (front_bin[np.minimum(pos, len(front_bin) - 1)] == unwrapped)
    i = np.flatnonzero(has)
    front = front_chord[pos[i]]
    i, front = i[front != chord[i]], front[front != chord[i]]
    # the part of the bin chord i covers, in the bin's bearings
    p_lo = np.maximum(lo[chord[i]], b_lo[i])
    p_hi = np.minimum(hi[chord[i]], b_hi[i])
    margin = 1.0 - 1e-9
    hidden = np.ones(len(i), bool)
    for bearing in (p_lo, p_hi):
        mine, theirs = horizontal_range(chord[i], bearing), horizontal_range(front, bearing)
        hidden &= (theirs > 0) & np.isfinite(theirs) & (theirs < mine * margin) & np.isfinite(mine)
    keep[i[hidden]] = False
    return keep, full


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

"""ROS message contents -> arrays: images, depth, camera info, laser scans, IMU, TF (no bag I/O).

Each function takes a message as ``rosbags`` deserialises it (ROS1 or ROS2: field names as the
message definitions spell them, e.g. CameraInfo's ``K`` in ROS1 and ``k`` in ROS2) and returns
numpy arrays in laserline's units, following the definitions and REPs:

- sensor_msgs/Image: rows ``step`` bytes apart, ``is_bigendian`` for multi-byte pixels. Colour
  encodings rgb8, bgr8, rgba8, bgra8, mono8 (and mono16, scaled to 8 bits); depth per REP 118:
  16UC1 (and mono16) in millimetres with 0 = invalid, 32FC1 in metres with NaN = invalid
  (+-inf: too far / too close, also invalid).
- sensor_msgs/CompressedImage: ``format`` naming jpeg or png (image_transport's "rgb8; jpeg
  compressed bgr8" included); depth from compressed_depth_image_transport ("16UC1;
  compressedDepth png": a 12-byte header, then a 16-bit PNG in millimetres; "32FC1;
  compressedDepth": inverse depth quantised as depth = a / (v - b), v = 0 invalid).
- sensor_msgs/CameraInfo: K, the size and the distortion (plumb_bob's k1 k2 t1 t2 k3; empty or
  all-zero = none; rational_polynomial only with k4..k6 = 0); binning and ROI must be trivial.
- sensor_msgs/LaserScan per REP 117: ranges outside [range_min, range_max] are discarded,
  +inf = no return, -inf = too close, NaN = an error; beam k at angle_min + k angle_increment
  (any span: -pi..pi, 0..2pi, a 270 degree fan), measured at header.stamp + k time_increment
  (time_increment 0: every beam at the stamp); intensities may be empty.

Names are normalised in one place: ``frame_name`` (tf2 drops a leading slash: old ROS1 TF's
``/base_link`` is ``base_link``) and ``same_topic`` (``right_scan`` is ``/right_scan``).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import cv2
import numpy as np

from ...core.frame import rgb_from_bgr
from ...geometry.camera import PinholeCamera

__all__ = [
    "MessageError",
    "frame_name",
    "topic_key",
    "same_topic",
    "LaserInfo",
    "laser_info",
    "is_full_circle",
    "stamp_ns",
    "decode_colour",
    "decode_depth",
    "CameraModel",
    "camera_model",
    "ScanMessage",
    "scan_message",
    "header_of_raw",
    "COLOUR_ENCODINGS",
    "DEPTH_ENCODINGS",
]

COLOUR_ENCODINGS = ("rgb8", "bgr8", "rgba8", "bgra8", "mono8", "mono16")
DEPTH_ENCODINGS = ("16UC1", "mono16", "32FC1")


class MessageError(ValueError):
    """A message this reader cannot use (an unsupported encoding, sizes that do not agree)."""


def frame_name(frame_id: str) -> str:
    """A TF frame id as tf2 compares it: without a leading slash (``/base_link`` -> ``base_link``)."""
    f = str(frame_id).strip()
    return f[1:] if f.startswith("/") else f


def topic_key(topic: str) -> str:
    """A topic name with one leading slash, so ``right_scan`` and ``/right_scan`` compare equal."""
    return "/" + str(topic).strip().lstrip("/")


def same_topic(a: str, b: str) -> bool:
    return topic_key(a) == topic_key(b)


def field(msg, name: str):
    """A message field by its ROS1 or ROS2 spelling (CameraInfo's K / k, D / d, ...)."""
    for n in (name, name.lower(), name.upper()):
        if hasattr(msg, n):
            return getattr(msg, n)
    raise MessageError(f"message has no field {name!r}")


def stamp_ns(msg) -> int:
    """header.stamp of a message as int64 nanoseconds."""
    s = msg.header.stamp
    return int(s.sec) * 1_000_000_000 + int(s.nanosec)


def header_of_raw(raw: bytes, ros2: bool) -> tuple[int, str]:
    """(header.stamp ns, header.frame_id) read straight from a serialised message whose first
    field is a std_msgs/Header (Image, CompressedImage, CameraInfo, LaserScan, Imu): ROS1's
    uint32 seq, uint32 sec, uint32 nsec, string; ROS2 CDR's 4-byte encapsulation header, int32
    sec, uint32 nanosec, string (length with its NUL). Spares deserialising a whole image. The
    frame id comes normalised (``frame_name``)."""
    try:
        if ros2:
            little = raw[1] in (1, 3)  # CDR_LE / PL_CDR_LE
            end = "<" if little else ">"
            sec, nsec, n = struct.unpack_from(end + "iII", raw, 4)
            frame = raw[16 : 16 + max(n - 1, 0)].decode("utf-8", "replace")
        else:
            _, sec, nsec, n = struct.unpack_from("<IIII", raw, 0)
            frame = raw[16 : 16 + n].decode("utf-8", "replace")
    except struct.error as exc:
        raise MessageError(f"message too short for a header ({len(raw)} bytes)") from exc
    return sec * 1_000_000_000 + nsec, frame_name(frame)


def _pixels(msg, channels: int, dtype: np.dtype) -> np.ndarray:
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8).ravel()
    bpp = channels * np.dtype(dtype).itemsize
    if h <= 0 or w <= 0:
        raise MessageError(f"image of {w}x{h} pixels")
    if step < w * bpp or data.size < h * step - (step - w * bpp):
        raise MessageError(
            f"{msg.encoding} image {w}x{h}: step {step} and {data.size} data bytes do not hold {w * bpp} bytes a row"
        )
    if data.size >= h * step:
        rows = data[: h * step].reshape(h, step)
    else:  # the last row's padding left out: every pixel is there
        rows = np.zeros(h * step, np.uint8)
        rows[: data.size] = data
        rows = rows.reshape(h, step)
    dt = np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<")
    pixels = rows[:, : w * bpp].view(dt).reshape((h, w, channels) if channels > 1 else (h, w))
    return np.array(pixels, np.dtype(dtype).newbyteorder("="))  # one copy: the image owns its memory


def _is_compressed(msg) -> bool:
    return hasattr(msg, "format") and not hasattr(msg, "encoding")


def decode_colour(msg) -> np.ndarray:
    """Image or CompressedImage -> (H, W, 3) uint8 RGB."""
    if _is_compressed(msg):
        fmt = str(msg.format).lower()
        if not any(k in fmt for k in ("jpeg", "jpg", "png")):
            raise MessageError(f"compressed image format {msg.format!r} is not jpeg or png")
        bgr = cv2.imdecode(np.frombuffer(bytes(np.asarray(msg.data, np.uint8)), np.uint8), cv2.IMREAD_COLOR)
        if bgr is None:
            raise MessageError(f"compressed image ({msg.format!r}) does not decode")
        return rgb_from_bgr(bgr)
    enc = str(msg.encoding)
    if enc == "rgb8":
        return _pixels(msg, 3, np.uint8)
    if enc == "bgr8":
        return rgb_from_bgr(_pixels(msg, 3, np.uint8))
    if enc == "rgba8":
        return np.ascontiguousarray(_pixels(msg, 4, np.uint8)[..., :3])
    if enc == "bgra8":
        return rgb_from_bgr(_pixels(msg, 4, np.uint8))
    if enc == "mono8":
        return np.repeat(_pixels(msg, 1, np.uint8)[..., None], 3, axis=2)
    if enc == "mono16":
        return np.repeat((_pixels(msg, 1, np.uint16) >> 8).astype(np.uint8)[..., None], 3, axis=2)
    raise MessageError(f"colour encoding {enc!r} is not supported (use one of {', '.join(COLOUR_ENCODINGS)})")


def decode_depth(msg) -> np.ndarray:
    """Image or CompressedImage depth -> (H, W) float32 metres, 0 = invalid (REP 118)."""
    if _is_compressed(msg):
        fmt = str(msg.format)
        if "compresseddepth" not in fmt.lower():
            raise MessageError(f"compressed depth format {fmt!r} is not compressedDepth")
        raw = bytes(np.asarray(msg.data, np.uint8))
        if len(raw) < 12:
            raise MessageError("compressedDepth message shorter than its 12-byte header")
        _, qa, qb = struct.unpack_from("<iff", raw, 0)
        img = cv2.imdecode(np.frombuffer(raw[12:], np.uint8), cv2.IMREAD_UNCHANGED)
        if img is None or img.dtype != np.uint16 or img.ndim != 2:
            raise MessageError(f"compressedDepth ({fmt!r}) does not hold a 16-bit single-channel PNG")
        if fmt.upper().startswith("32FC1"):
            v = img.astype(np.float64)
            with np.errstate(divide="ignore"):
                d = np.where(v > 0, qa / (v - qb), 0.0)
            return np.where(np.isfinite(d) & (d > 0), d, 0).astype(np.float32)
        return img.astype(np.float32) / 1000.0
    enc = str(msg.encoding)
    if enc in ("16UC1", "mono16"):
        return np.divide(_pixels(msg, 1, np.uint16), np.float32(1000.0), dtype=np.float32)
    if enc == "32FC1":
        d = _pixels(msg, 1, np.float32)
        return np.where(np.isfinite(d) & (d > 0), d, 0).astype(np.float32)
    raise MessageError(f"depth encoding {enc!r} is not supported (REP 118: {', '.join(DEPTH_ENCODINGS)})")


@dataclass(frozen=True)
class CameraModel:
    """A CameraInfo as laserline uses it: the pinhole camera after undistortion and the lens's
    plumb_bob coefficients (k1, k2, t1, t2, k3; zeros where the image has no distortion)."""

    camera: PinholeCamera
    distortion: tuple[float, ...]
    frame_id: str

    @property
    def distorted(self) -> bool:
        return any(abs(d) > 0 for d in self.distortion)


def camera_model(msg, rectified: bool = False) -> CameraModel:
    """CameraInfo -> CameraModel. ``rectified``: the image topic is already rectified (image_rect):
    its camera is P's left 3x3 and it has no distortion."""
    w, h = int(msg.width), int(msg.height)
    if w <= 0 or h <= 0:
        raise MessageError(f"camera_info of size {w}x{h}")
    if int(msg.binning_x) > 1 or int(msg.binning_y) > 1:
        raise MessageError(f"camera_info binning {msg.binning_x}x{msg.binning_y} is not supported")
    roi = msg.roi
    if int(roi.width) not in (0, w) or int(roi.height) not in (0, h) or int(roi.x_offset) or int(roi.y_offset):
        raise MessageError("camera_info with a region of interest is not supported")
    K = np.asarray(field(msg, "K"), np.float64).reshape(3, 3)
    if rectified:
        P = np.asarray(field(msg, "P"), np.float64).reshape(3, 4)
        K = P[:, :3]
    if not (np.isfinite(K).all() and K[0, 0] > 0 and K[1, 1] > 0):
        raise MessageError(f"camera_info K {K.ravel().tolist()} has no positive focal lengths")
    D = [float(d) for d in np.asarray(field(msg, "D"), np.float64).ravel()]
    model = str(msg.distortion_model).strip().lower()
    if rectified or not any(D):
        dist = (0.0,) * 5
    elif model == "plumb_bob" and len(D) >= 5:
        dist = tuple(D[:5])
    elif model == "rational_polynomial" and len(D) >= 5 and not any(D[5:]):
        dist = tuple(D[:5])
    else:
        raise MessageError(
            f"distortion model {msg.distortion_model!r} with {len(D)} coefficients is not supported "
            f"(plumb_bob, or rational_polynomial with k4..k6 = 0)"
        )
    cam = PinholeCamera(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), w, h)
    return CameraModel(cam, dist, frame_name(msg.header.frame_id))


@dataclass(frozen=True)
class ScanMessage:
    """One LaserScan, its rays as REP 117 defines them: (B,) angles in the laser frame, (B,)
    ranges (NaN where discarded), (B,) ray times relative to ``stamp_ns`` (seconds), how many
    ranges were NaN (an error in the driver's terms), and whether the beams go all round
    (``is_full_circle``: the last beam then neighbours the first across the seam)."""

    stamp_ns: int
    frame_id: str
    angles_rad: np.ndarray
    ranges_m: np.ndarray
    ray_offsets_s: np.ndarray
    nan_count: int
    full_circle: bool
    range_max_m: float = math.inf  # the message's range_max: the sensor's reach

    def ray_stamps_ns(self, deskew: bool = True) -> np.ndarray:
        """(B,) int64: each ray's time (header.stamp plus its offset), or the header's for every
        ray where ``deskew`` is off (the whole scan placed at its stamp)."""
        if not deskew:
            return np.full(len(self.ray_offsets_s), self.stamp_ns, np.int64)
        return self.stamp_ns + np.round(self.ray_offsets_s * 1e9).astype(np.int64)

    def points_laser(self) -> np.ndarray:
        """(B, 3) end points in the laser frame (z = 0), NaN rows where the beam has no return."""
        r = self.ranges_m
        return np.stack([r * np.cos(self.angles_rad), r * np.sin(self.angles_rad), np.zeros_like(r)], axis=-1)


def scan_message(msg) -> ScanMessage:
    """LaserScan -> ScanMessage; MessageError where its angles do not fit its ranges."""
    r = np.asarray(msg.ranges, dtype=np.float64).ravel()
    a0, a1, inc = float(msg.angle_min), float(msg.angle_max), float(msg.angle_increment)
    if not (np.isfinite([a0, a1, inc]).all() and inc != 0):
        raise MessageError(f"LaserScan angle_min {a0}, angle_max {a1}, angle_increment {inc}: not a beam grid")
    expected = int(round((a1 - a0) / inc)) + 1
    if expected < 1 or abs(expected - len(r)) > 1:
        raise MessageError(
            f"LaserScan angles do not fit its ranges: angle_min {a0:.6g} .. angle_max {a1:.6g} rad "
            f"in steps of {inc:.6g} make {max(expected, 0)} beams, the message has {len(r)} ranges"
        )
    lo, hi = float(msg.range_min), float(msg.range_max)
    nan = int(np.isnan(r).sum())
    with np.errstate(invalid="ignore"):
        keep = np.isfinite(r) & (r >= lo) & (r <= hi)
    ranges = np.where(keep, r, np.nan)
    k = np.arange(len(r))
    ti = float(msg.time_increment)
    if not np.isfinite(ti):
        raise MessageError(f"LaserScan time_increment {ti} is not a number of seconds")
    return ScanMessage(
        stamp_ns(msg),
        frame_name(msg.header.frame_id),
        a0 + inc * k,
        ranges,
        ti * k,
        nan,
        is_full_circle(inc, len(r)),
        hi if math.isfinite(hi) and hi > 0 else math.inf,
    )


def is_full_circle(angle_increment_rad: float, beams: int) -> bool:
    """Whether beams at this increment go all round: the seam between the last beam and the
    first (2 pi - (beams - 1) |increment|) is at most 2.5 increments wide (an RPLidar's 720 beams
    leave a seam of two), or the beams overlap there (a 0 .. 2 pi scan repeating its first bearing)."""
    inc = abs(float(angle_increment_rad))
    return beams >= 3 and 2 * np.pi - (beams - 1) * inc <= 2.5 * inc


@dataclass(frozen=True)
class LaserInfo:
    """What ``inspect`` shows of a LaserScan topic: its first message's geometry and timing."""

    frame_id: str
    beams: int
    angle_min_rad: float
    angle_max_rad: float
    angle_increment_rad: float
    range_min_m: float
    range_max_m: float
    time_increment_s: float
    scan_time_s: float
    intensities: int
    full_circle: bool

    @property
    def seam_rad(self) -> float:
        """The gap between the last beam and the first, going on round the circle."""
        return 2 * np.pi - (self.beams - 1) * abs(self.angle_increment_rad)

    def line(self) -> str:
        deg = np.degrees
        span = (
            f"full circle (seam {deg(self.seam_rad):.2f} deg)"
            if self.full_circle
            else f"{deg(abs(self.angle_increment_rad) * (self.beams - 1)):.1f} deg fan"
        )
        ti = (
            f"time_increment {self.time_increment_s * 1e6:.1f} us (beams deskewed)"
            if self.time_increment_s
            else "time_increment 0 (every beam at the stamp: no deskew)"
        )
        return (
            f"{self.beams} beams, angles {deg(self.angle_min_rad):.2f} .. {deg(self.angle_max_rad):.2f} deg "
            f"in steps of {deg(self.angle_increment_rad):.4f} deg, {span}; ranges {self.range_min_m:g} .. "
            f"{self.range_max_m:g} m; {ti}, scan_time {self.scan_time_s * 1e3:.1f} ms; "
            f"{self.intensities or 'no'} intensities"
        )


def laser_info(msg) -> LaserInfo:
    """LaserScan -> LaserInfo (no checks: inspect shows what the message says)."""
    n = len(np.asarray(msg.ranges).ravel())
    return LaserInfo(
        frame_name(msg.header.frame_id),
        n,
        float(msg.angle_min),
        float(msg.angle_max),
        float(msg.angle_increment),
        float(msg.range_min),
        float(msg.range_max),
        float(msg.time_increment),
        float(msg.scan_time),
        len(np.asarray(msg.intensities).ravel()),
        is_full_circle(float(msg.angle_increment), n) if n else False,
    )

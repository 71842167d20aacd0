"""The record schema: every column a record set can hold, and what a sample is.

A record set stores samples as columns (one HDF5 dataset each, stacked along axis 0). This
module is the one place that names them: dtype, per-sample shape, the layer that holds them
and whether they have resized copies. Layers:

- ``base``: what the frame gives (image, depth, camera, gravity, floor, quality) plus the
  first laser's columns;
- ``laser``: a laser's columns (reference, scans, origin, height); the base set holds the first
  laser, an overlay set ``laser-<h>m/`` each further height, in the base's shard layout;
- ``sweep``: the height-sweep overlay (``laserline sweep``).

A column with resized copies is stored again per ``Size`` as ``<name>_<W>x<H>`` (e.g.
``rgb_320x256``), beside the full-resolution one in the same shard. ``Sample`` is what a sample
maker returns; ``Sample.columns`` turns it into one row of columns per layer, ``pack_columns``
stacks rows into a shard's arrays, checked against the schema. ``SCHEMA_VERSION`` goes up
whenever a column changes meaning; a reader refuses other versions with the reason.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import MISSING, dataclass, field, fields
from enum import Enum
from typing import Any

import numpy as np

from ..geometry.camera import PinholeCamera, Size
from ..geometry.reference import ReferenceMaps
from ..geometry.scan import LaserScan

__all__ = [
    "SCHEMA_VERSION",
    "Layer",
    "Column",
    "COLUMNS",
    "column_name",
    "split_column_name",
    "LaserPart",
    "Sample",
    "ColumnSet",
    "RawSyncColumns",
    "AccelGravityColumns",
    "BagSyncColumns",
    "BagGravityColumns",
    "LaserPixelColumns",
    "CombinedReferenceColumns",
    "BagLaserDepthColumns",
    "COLUMN_SETS",
    "pack_columns",
    "SampleStack",
    "OVERLAY_DIR_FORMAT",
    "overlay_dir_name",
    "scan_columns",
    "scan_from_columns",
]

SCHEMA_VERSION = 2  # 2: ReferenceSpec in the manifest, noise seeded by frame id, relative overlay base paths

OVERLAY_DIR_FORMAT = "laser-{:.2f}m"


def overlay_dir_name(height_m: float) -> str:
    """The overlay set of the laser at ``height_m``: "laser-0.40m"."""
    return OVERLAY_DIR_FORMAT.format(height_m)


class Layer(str, Enum):
    BASE = "base"
    LASER = "laser"
    SWEEP = "sweep"


@dataclass(frozen=True)
class Column:
    """One column: numpy dtype ("str" for UTF-8 strings), the per-sample shape (names for sizes
    that vary: H, W image rows/columns, B beams, K sweep heights), its layer, whether it has
    resized copies, whether it is stored once per shard (``shared``), what it holds, and the
    codec of its per-sample arrays of two or more dimensions (records.writer.CODECS; the
    manifest lists them under ``codecs``)."""

    name: str
    dtype: str
    shape: tuple[int | str, ...]
    layer: Layer
    doc: str
    resized: bool = False
    shared: bool = False
    codec: str | None = None  # None: by type and shape (codec_name)

    @property
    def codec_name(self) -> str:
        """The codec of its per-sample arrays (records.writer.CODECS): ``codec`` if given, else
        "zstd1" for one-byte types (images, masks), "blosc-lz4+shuffle" for wider images (depth
        maps: the fastest to write and read, ~10 % larger than zstd), "zstd1+shuffle" for the rest."""
        if self.codec is not None:
            return self.codec
        if self.dtype != "str" and np.dtype(self.dtype).itemsize == 1:
            return "zstd1"
        return "blosc-lz4+shuffle" if "H" in self.shape and "W" in self.shape else "zstd1+shuffle"

    @property
    def stored_codec(self) -> str:
        """The codec its shards hold it in: ``codec_name`` for per-sample arrays (one dimension
        or more per sample), "none" for scalars per sample, shared columns and strings."""
        return self.codec_name if self.shape and not self.shared and self.dtype != "str" else "none"


_COLUMNS = [
    Column("rgb", "uint8", ("H", "W", 3), Layer.BASE, "colour image", resized=True),
    Column("depth", "float32", ("H", "W"), Layer.BASE, "ground-truth depth, metres, 0 = missing", resized=True),
    Column(
        "raw_depth",
        "float32",
        ("H", "W"),
        Layer.BASE,
        "the depth sensor's own depth, metres, 0 = missing",
        resized=True,
    ),
    Column("intrinsics", "float32", (3, 3), Layer.BASE, "camera matrix K of the images", resized=True),
    Column("gravity_cam", "float32", (3,), Layer.BASE, "unit gravity (down) in the camera frame"),
    Column("camera_height_m", "float32", (), Layer.BASE, "camera centre above the floor plane, metres"),
    Column("frame_id", "str", (), Layer.BASE, "the dataset's own name of the frame"),
    Column("scene", "str", (), Layer.BASE, "scene (NYU) or drive (KITTI)"),
    Column("quality", "str", (), Layer.BASE, "JSON: gravity and floor rules, confidence, flags (laserline.quality)"),
    # NYU raw scenes
    Column(
        "gravity_accel_cam", "float32", (3,), Layer.BASE, "NYU raw: the accelerometer's gravity in the camera frame"
    ),
    Column(
        "gravity_accel_angle_deg", "float32", (), Layer.BASE, "NYU raw: angle between accelerometer and stored gravity"
    ),
    Column(
        "time_s",
        "float64",
        (),
        Layer.BASE,
        "NYU raw: the depth frame's Unix time; bags: the image's header.stamp, seconds",
    ),
    Column("rgb_offset_s", "float32", (), Layer.BASE, "NYU raw: colour image time minus depth time, seconds"),
    Column("accel_offset_s", "float32", (), Layer.BASE, "NYU raw: accelerometer time minus depth time, seconds"),
    Column("accel_counts", "float32", (4,), Layer.BASE, "NYU raw: accelerometer x, y, z counts and tilt (deg)"),
    # robot bags
    Column("scan_offset_s", "float32", (), Layer.BASE, "bags: the scan's header.stamp minus the image's, seconds"),
    Column(
        "depth_offset_s",
        "float32",
        (),
        Layer.BASE,
        "bags: the depth image's header.stamp minus the image's (NaN: none)",
    ),
    Column("gravity_tf_cam", "float32", (3,), Layer.BASE, "bags: -z of the gravity frame (TF) in the camera frame"),
    Column("gravity_tf_angle_deg", "float32", (), Layer.BASE, "bags: angle between the TF gravity and the stored one"),
    Column("gravity_imu_cam", "float32", (3,), Layer.BASE, "bags: the IMU's gravity in the camera frame (NaN: none)"),
    Column(
        "gravity_imu_angle_deg", "float32", (), Layer.BASE, "bags: angle between the IMU gravity and the stored one"
    ),
    Column("gravity_depth_cam", "float32", (3,), Layer.BASE, "bags: Gupta's gravity from the depth (NaN: no depth)"),
    Column(
        "gravity_depth_angle_deg", "float32", (), Layer.BASE, "bags: angle between the depth gravity and the stored one"
    ),
    Column(
        "laser_depth_residual_m",
        "float32",
        (),
        Layer.BASE,
        "bags: median distance of the laser's returns to the depth's local planes, metres (NaN: none meets one)",
    ),
    # one laser
    Column(
        "reference",
        "float32",
        ("H", "W"),
        Layer.LASER,
        "reference depth, metres (0 where laser_valid is 0)",
        resized=True,
    ),
    Column("scan_ranges", "float32", ("B",), Layer.LASER, "horizontal ranges from laser_origin_level, NaN = no return"),
    Column("scan_ranges_filtered", "float32", ("B",), Layer.LASER, "the ranges after median filter + interpolation"),
    Column(
        "scan_angles", "float32", ("B",), Layer.LASER, "bearing of each beam in the level frame, radians", shared=True
    ),
    Column("scan_angle_min_rad", "float64", (), Layer.LASER, "the first beam's bearing, exactly", shared=True),
    Column(
        "scan_angle_increment_rad", "float64", (), Layer.LASER, "the bearing step between beams, exactly", shared=True
    ),
    Column(
        "scan_full_circle",
        "uint8",
        (),
        Layer.LASER,
        "1 = the beams go all round (the last meets the first)",
        shared=True,
    ),
    Column("laser_origin_level", "float32", (3,), Layer.LASER, "the laser's position in the level frame, metres"),
    Column("laser_height_m", "float32", (), Layer.LASER, "the laser plane's height above the floor, metres"),
    Column("laser_valid", "uint8", (), Layer.LASER, "1 = the scan has a return; 0 = empty scan, reference 0"),
    Column(
        "laser_pixels",
        "uint8",
        ("H", "W"),
        Layer.BASE,
        "KITTI: 1 where one of the input laser's own points (the chosen ring or band) projects, "
        "as the ground truth's projection rounds",
    ),
    # all lasers in one (prep-nyu --combine-lasers; geometry/combine.py): in the base set
    Column(
        "reference_combined",
        "float32",
        ("H", "W"),
        Layer.BASE,
        "one reference from every laser with a return: each owns the height band nearest its plane, metres",
        resized=True,
    ),
    # height sweeps
    Column(
        "height_above_floor_m",
        "float32",
        ("H", "W"),
        Layer.SWEEP,
        "each pixel's ground-truth point above the floor, NaN = none",
    ),
    Column(
        "mounted_reference",
        "float32",
        ("K", "H", "W"),
        Layer.SWEEP,
        "reference with the laser mounted at each sweep height",
        resized=True,
    ),
    Column("mounted_laser_valid", "uint8", ("K",), Layer.SWEEP, "1 where the mounted laser has a return"),
]
COLUMNS: dict[str, Column] = {c.name: c for c in _COLUMNS}


def column_name(name: str, size: Size | None = None) -> str:
    """The stored name of a column at a size: ``rgb`` (full resolution) or ``rgb_320x256``."""
    col = COLUMNS[name]
    if size is None:
        return name
    if not col.resized:
        raise KeyError(f"column {name!r} has no resized copies")
    return name + size.suffix


def split_column_name(stored: str) -> tuple[Column, Size | None]:
    """(column, size or None) of a stored name; KeyError for a name the schema does not know."""
    if stored in COLUMNS:
        return COLUMNS[stored], None
    base, _, size = stored.rpartition("_")
    if base in COLUMNS and COLUMNS[base].resized:
        try:
            return COLUMNS[base], Size.parse(size)
        except ValueError:
            pass
    raise KeyError(f"{stored!r} is not a column of record schema {SCHEMA_VERSION}")


class ColumnSet:
    """The values, for one sample, of a group of the schema's columns that only some sources have
    (NYU raw's synchronisation, a bag's offsets and gravity priors, KITTI's laser pixels, ...): a
    frozen dataclass whose field names are the columns' names. ``columns(sizes)`` gives {stored
    name: value} of the fields that are not None (a None field is a column this sample leaves out)."""

    def columns(self, sizes: tuple[Size, ...] = ()) -> dict[str, Any]:
        out = {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None}
        unknown = sorted(set(out) - set(COLUMNS))
        if unknown:
            raise KeyError(f"{type(self).__name__}: {unknown} are not columns of record schema {SCHEMA_VERSION}")
        return out

    @classmethod
    def from_row(cls, row: Mapping[str, Any], sizes: tuple[Size, ...] = ()) -> ColumnSet | None:
        """The set's values in a stored row (None where the row lacks a column the set needs)."""
        names = [f.name for f in fields(cls)]
        needed = [f.name for f in fields(cls) if f.default is MISSING and f.default_factory is MISSING]
        if not all(n in row for n in needed) or not any(n in row for n in names):
            return None
        return cls(**{n: row[n] for n in names if n in row})


@dataclass(frozen=True)
class RawSyncColumns(ColumnSet):
    """NYU raw: the depth frame's time and how far its colour image and accelerometer record were
    from it (seconds), and the accelerometer's x, y, z counts and tilt."""

    time_s: float
    rgb_offset_s: float
    accel_offset_s: float
    accel_counts: np.ndarray


@dataclass(frozen=True)
class AccelGravityColumns(ColumnSet):
    """NYU raw: the accelerometer's gravity in the camera frame and its angle to the stored one."""

    gravity_accel_cam: np.ndarray
    gravity_accel_angle_deg: float


@dataclass(frozen=True)
class BagSyncColumns(ColumnSet):
    """Bags: the image's header.stamp, and its scan's and depth image's stamps minus it (seconds)."""

    time_s: float
    scan_offset_s: float
    depth_offset_s: float


@dataclass(frozen=True)
class BagGravityColumns(ColumnSet):
    """Bags: each gravity prior in the camera frame (TF's gravity frame, the IMU, Gupta on the
    depth), and its angle to the stored gravity; None where the bag has no such prior."""

    gravity_tf_cam: np.ndarray | None = None
    gravity_imu_cam: np.ndarray | None = None
    gravity_depth_cam: np.ndarray | None = None
    gravity_tf_angle_deg: float | None = None
    gravity_imu_angle_deg: float | None = None
    gravity_depth_angle_deg: float | None = None


@dataclass(frozen=True)
class BagLaserDepthColumns(ColumnSet):
    """Bags with a depth topic: how far the laser's returns lie from the depth's surfaces (the
    median point-to-plane distance, metres; geometry.calibration.median_plane_distance)."""

    laser_depth_residual_m: float


@dataclass(frozen=True)
class LaserPixelColumns(ColumnSet):
    """KITTI: the input laser's own pixels (H, W) uint8, as the ground truth's projection rounds them."""

    laser_pixels: np.ndarray


@dataclass(frozen=True)
class CombinedReferenceColumns(ColumnSet):
    """prep-nyu --combine-lasers: the one reference of every laser, at full resolution and at each size."""

    full: np.ndarray
    resized: Mapping[Size, np.ndarray] = field(default_factory=dict)

    def columns(self, sizes: tuple[Size, ...] = ()) -> dict[str, Any]:
        return {
            "reference_combined": self.full,
            **{column_name("reference_combined", s): self.resized[s] for s in sizes},
        }

    @classmethod
    def from_row(cls, row: Mapping[str, Any], sizes: tuple[Size, ...] = ()) -> CombinedReferenceColumns | None:
        if "reference_combined" not in row:
            return None
        return cls(row["reference_combined"], {s: row[column_name("reference_combined", s)] for s in sizes})


@dataclass(frozen=True)
class LaserPart:
    """One laser of a sample: its height above the floor, its origin in the level frame, and the
    reference maps (None where the scan has no return: stored as NaN ranges, reference 0)."""

    height_m: float
    origin_level: np.ndarray
    beams: int
    maps: ReferenceMaps | None

    def columns(self, sizes: tuple[Size, ...], image_shape: tuple[int, int]) -> dict[str, Any]:
        if self.maps is None:
            nan = np.full(self.beams, np.nan, np.float32)
            row = {
                "reference": np.zeros(image_shape, np.float32),
                "scan_ranges": nan,
                "scan_ranges_filtered": nan,
                "laser_valid": np.uint8(0),
            }
            row.update({column_name("reference", s): np.zeros((s.height, s.width), np.float32) for s in sizes})
        else:
            m = self.maps
            row = {
                "reference": m.full,
                "scan_ranges": m.scan.ranges_m,
                "scan_ranges_filtered": m.scan_filtered.ranges_m,
                "laser_valid": np.uint8(1),
            }
            row.update({column_name("reference", s): m.resized[s] for s in sizes})
        row["laser_origin_level"] = self.origin_level
        row["laser_height_m"] = np.float32(self.height_m)
        return row

    @classmethod
    def from_row(cls, row: Mapping[str, Any], sizes: tuple[Size, ...] = ()) -> LaserPart:
        """The laser of a stored row (its scans, with the shard's shared scan columns)."""
        maps = None
        if int(row["laser_valid"]):
            maps = ReferenceMaps(
                scan_from_columns(row),
                scan_from_columns(row, filtered=True),
                row["reference"],
                {s: row[column_name("reference", s)] for s in sizes},
            )
        return cls(
            float(row["laser_height_m"]),
            np.asarray(row["laser_origin_level"], np.float64),
            len(row["scan_ranges"]),
            maps,
        )


@dataclass(frozen=True)
class Sample:
    """What a sample maker returns for one frame: the frame's part (image, depth, camera, the
    gravity and floor decided, quality), one LaserPart per laser (the first in the base set), and
    the columns only some sources have (``column_sets``, ColumnSet)."""

    frame_id: str
    scene: str
    rgb: np.ndarray
    depth_m: np.ndarray
    raw_depth_m: np.ndarray
    camera: PinholeCamera
    gravity_cam: np.ndarray
    camera_height_m: float
    quality: Mapping[str, Any]
    lasers: tuple[LaserPart, ...]
    column_sets: tuple[ColumnSet, ...] = ()

    def columns(self, layer_index: int, sizes: tuple[Size, ...]) -> dict[str, Any]:
        """One row of columns: layer 0 is the base set (the frame plus the first laser), layer k
        the overlay of laser k. Resized copies of images and depth come from camera.resize."""
        from ..geometry.camera import resize_depth, resize_image

        laser = self.lasers[layer_index].columns(sizes, self.depth_m.shape)
        if layer_index > 0:
            return laser
        row: dict[str, Any] = {
            "rgb": self.rgb,
            "depth": self.depth_m,
            "raw_depth": self.raw_depth_m,
            "intrinsics": self.camera.K,
            "gravity_cam": self.gravity_cam,
            "camera_height_m": self.camera_height_m,
            "frame_id": self.frame_id,
            "scene": self.scene,
            "quality": json.dumps(dict(self.quality), sort_keys=True, allow_nan=False),
        }
        for s in sizes:
            row[column_name("rgb", s)] = resize_image(self.rgb, s)
            row[column_name("depth", s)] = resize_depth(self.depth_m, s)
            row[column_name("raw_depth", s)] = resize_depth(self.raw_depth_m, s)
            row[column_name("intrinsics", s)] = self.camera.resize(s).K
        for cs in self.column_sets:
            row.update(cs.columns(sizes))
        row.update(laser)
        return row

    @classmethod
    def from_row(cls, row: Mapping[str, Any], sizes: tuple[Size, ...] = ()) -> Sample:
        """The sample of a stored row (every column of one sample, records.reader.RecordSet.row,
        the shard's shared scan columns included; its resized copies at ``sizes``):
        ``Sample.from_row(row, sizes).columns(0, sizes)`` packs to the row's own bytes. Its one
        laser is the row's (an overlay's, where the row was read through one)."""
        depth = np.asarray(row["depth"], np.float32)
        camera = PinholeCamera.from_matrix(np.asarray(row["intrinsics"], np.float64), depth.shape[1], depth.shape[0])
        sets = tuple(cs for cls_ in COLUMN_SETS if (cs := cls_.from_row(row, sizes)) is not None)
        return cls(
            str(row["frame_id"]),
            str(row["scene"]),
            np.asarray(row["rgb"]),
            depth,
            np.asarray(row["raw_depth"], np.float32),
            camera,
            np.asarray(row["gravity_cam"], np.float64),
            float(row["camera_height_m"]),
            json.loads(row["quality"]),
            (LaserPart.from_row(row, sizes),),
            sets,
        )


COLUMN_SETS: tuple[type[ColumnSet], ...] = (
    RawSyncColumns,
    AccelGravityColumns,
    BagSyncColumns,
    BagGravityColumns,
    BagLaserDepthColumns,
    LaserPixelColumns,
    CombinedReferenceColumns,
)


def scan_columns(angle_min_rad: float, angle_increment_rad: float, count: int, full_circle: bool) -> dict[str, Any]:
    """The shared scan columns of a shard, from its bearing grid."""
    return {
        "scan_angles": (angle_min_rad + angle_increment_rad * np.arange(count)).astype(np.float32),
        "scan_angle_min_rad": np.float64(angle_min_rad),
        "scan_angle_increment_rad": np.float64(angle_increment_rad),
        "scan_full_circle": np.uint8(bool(full_circle)),
    }


def scan_from_columns(row: Mapping[str, Any], filtered: bool = False) -> LaserScan:
    """The laser scan of a record row (its raw ``scan_ranges``, or with ``filtered`` the
    ``scan_ranges_filtered``), exactly as prep made it: the replay of ``ReferenceSpec.make``
    on it gives the row's reference bit for bit."""
    ranges = np.asarray(row["scan_ranges_filtered" if filtered else "scan_ranges"], np.float64)
    return LaserScan(
        float(row["scan_angle_min_rad"]),
        float(row["scan_angle_increment_rad"]),
        ranges,
        np.asarray(row["laser_origin_level"], np.float64),
        float(row["laser_height_m"]),
        bool(row["scan_full_circle"]),
    )


class SampleStack:
    """The samples of one image column, (N,) + shape of dtype, kept as the N separate arrays:
    what ``np.stack`` would give (``np.asarray`` makes it), without the copy. The shard writer
    writes it sample by sample, one chunk each (the same bytes as from the stacked array)."""

    def __init__(self, samples: list[np.ndarray], dtype: np.dtype, shape: tuple[int, ...]) -> None:
        self.samples, self.dtype, self.shape = samples, np.dtype(dtype), (len(samples),) + tuple(shape)

    @property
    def ndim(self) -> int:
        return len(self.shape)

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, i: int) -> np.ndarray:
        return self.samples[i]

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        stacked = np.stack(self.samples) if self.samples else np.zeros(self.shape, self.dtype)
        return stacked if dtype is None else stacked.astype(dtype, copy=False)


def pack_columns(rows: list[dict[str, Any]], shared: dict[str, np.ndarray] | None = None) -> dict[str, Any]:
    """Stack rows (name -> one sample's value) into a shard's arrays, each cast to its schema
    dtype and checked against its per-sample shape; ``shared`` columns are stored once. Every
    row must hold the same columns. ValueError names the column at fault. Images (two or more
    dimensions per sample) come as SampleStack: the samples' own arrays, not a stacked copy."""
    arrays: dict[str, Any] = {}
    names = sorted(rows[0]) if rows else []
    for row in rows[1:]:
        if sorted(row) != names:
            raise ValueError(f"rows disagree on their columns: {sorted(set(row) ^ set(names))}")
    for name in names:
        col, _ = split_column_name(name)
        values = [row[name] for row in rows]
        if col.dtype == "str":
            arrays[name] = [str(v) for v in values]
            continue
        cast = [np.asarray(v, dtype=col.dtype) for v in values]
        shapes = {v.shape for v in cast}
        if len(shapes) > 1:
            raise ValueError(f"column {name!r}: the samples' shapes differ ({', '.join(map(str, sorted(shapes)))})")
        shape = cast[0].shape if cast else tuple(w if isinstance(w, int) else 0 for w in col.shape)
        if len(shape) != len(col.shape) or any(
            isinstance(want, int) and got != want for want, got in zip(col.shape, shape)
        ):
            raise ValueError(f"column {name!r}: per-sample shape {shape}, schema says {col.shape}")
        if len(shape) >= 2:
            arrays[name] = SampleStack([np.ascontiguousarray(v) for v in cast], col.dtype, shape)
        else:
            arrays[name] = np.stack(cast) if cast else np.zeros((0,) + shape, col.dtype)
    for name, value in (shared or {}).items():
        col, _ = split_column_name(name)
        if not col.shared:
            raise ValueError(f"column {name!r} is per sample, not shared")
        arrays[name] = np.asarray(value, dtype=col.dtype)
    return arrays

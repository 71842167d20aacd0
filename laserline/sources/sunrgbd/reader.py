"""SUN RGB-D (Song, Lichtenberg and Xiao, CVPR 2015): its frame folders, read as the toolbox reads them.

A frame folder (``SUNRGBD/kv1/NYUdata/NYU0001/``, ``SUNRGBD/kv2/kinect2data/<name>/``,
``SUNRGBD/realsense/...``, ``SUNRGBD/xtion/...``: at any depth under the root) holds

- ``image/*.jpg``: the colour image (the toolbox takes the first by name);
- ``depth/*.png``: 16-bit depth, millimetres with the bits rotated by three: the toolbox's
  ``read3dPoints.m`` reads ``bitor(bitshift(d, -3), bitshift(d, 16 - 3))``, i.e.
  ``(d >> 3) | (d << 13)`` on uint16, then / 1000 and every value over 8 m set to 8 m
  (capped, not dropped); 0 = no return. ``depth_bfx/*.png``: the refined (filled) maps in the
  same encoding;
- ``intrinsics.txt``: K, nine numbers row by row (``reshape(fscanf(..), [3, 3])'``). The
  toolbox's ``read_3d_pts_general.m`` back-projects pixel (x, y) on MATLAB's 1-based grid
  (``meshgrid(1:W, 1:H)``) as ``(x - cx) / fx``: here pixel centres are 0-based (u = x - 1), so
  the camera's cx, cy are the file's minus 1;
- ``extrinsics/*.txt``: the annotated tilt, the last file by name (the toolbox's
  ``filename(end)``), its first three rows and columns. The toolbox turns a camera point
  (x right, y down, z forward) into (x, z, -y), then ``Rtilt = T1 * E * T1'`` with
  T1 = [1 0 0; 0 0 1; 0 -1 0] gives the world, z up (``readframeSUNRGBD.m``). Gravity in the
  camera frame is therefore ``(Rtilt * T1)' * (0, 0, -1) = E' * (0, 1, 0)``, E's second row;
- ``scene.txt`` (optional): the scene category, kept as the frame's scene.

``allsplit.mat`` (SUNRGBDtoolbox/traintestSUNRGBD/, MATLAB v5) holds the cell arrays
``alltrain`` and ``alltest`` of folder paths such as ``/n/fs/sun3d/data/SUNRGBD/kv1/NYUdata/NYU0001``;
a folder is matched by the part after ``SUNRGBD/``.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
import scipy.io

from ...core.frame import Frame, clean_depth, rgb_from_bgr
from ...errors import FrameError, InputFileError
from ...geometry.camera import PinholeCamera
from ...quality import Flag, SkipReason

__all__ = [
    "SUN_DEPTH_CAP_M",
    "T_TOOLBOX_CAM",
    "SunFrameFiles",
    "SunFrames",
    "decode_depth",
    "encode_depth",
    "read_depth_png",
    "read_intrinsics",
    "read_extrinsics",
    "gravity_from_extrinsics",
    "find_frame_folders",
    "frame_key",
    "read_allsplit",
]

SUN_DEPTH_CAP_M = 8.0  # read3dPoints.m: depthInpaint(depthInpaint > 8) = 8
# read_3d_pts_general.m: a camera point (x, y, z) -> (x, z, -y), the toolbox's axes (then Rtilt, z up)
T_TOOLBOX_CAM = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
ORTHONORMAL_TOLERANCE = 1e-3  # an extrinsics matrix further from a rotation is a bad file
FRAME_PARTS = ("image", "depth")  # a folder holding either is a frame folder
SPLIT_KEYS = {"train": "alltrain", "test": "alltest"}


# -- the files of one frame --------------------------------------------------------------------
def decode_depth(stored: np.ndarray) -> np.ndarray:
    """(H, W) uint16 as stored -> (H, W) float32 metres, 0 = missing, capped at 8 m (read3dPoints.m)."""
    d = np.asarray(stored)
    if d.dtype != np.uint16 or d.ndim != 2:
        raise ValueError(f"depth must be a 2-D uint16 image, got {d.dtype} {d.shape}")
    mm = (d >> np.uint16(3)) | (d << np.uint16(13))
    return np.minimum(mm.astype(np.float32) / np.float32(1000), np.float32(SUN_DEPTH_CAP_M))


def encode_depth(depth_mm: np.ndarray) -> np.ndarray:
    """(H, W) whole millimetres -> the uint16 SUN RGB-D stores (bits rotated left by three)."""
    mm = np.asarray(depth_mm).astype(np.uint16)
    return (mm << np.uint16(3)) | (mm >> np.uint16(13))


def read_depth_png(path: Path) -> np.ndarray:
    """A depth PNG -> (H, W) float32 metres (decode_depth); InputFileError for an unreadable file."""
    stored = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if stored is None:
        raise InputFileError(path, "not a readable PNG image")
    if stored.dtype != np.uint16 or stored.ndim != 2:
        raise InputFileError(path, f"depth must be a 16-bit single-channel PNG, got {stored.dtype} {stored.shape}")
    return decode_depth(stored)


def _numbers(path: Path) -> list[list[float]]:
    """The whitespace-separated numbers of a text file, line by line (blank lines dropped)."""
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputFileError(path, f"cannot read: {exc}") from exc
    try:
        return [[float(v) for v in line.split()] for line in text.splitlines() if line.strip()]
    except ValueError as exc:
        raise InputFileError(path, f"not a matrix of numbers: {exc}") from exc


def read_intrinsics(path: Path, width: int, height: int) -> PinholeCamera:
    """``intrinsics.txt`` (nine numbers, row by row, MATLAB's 1-based pixel grid) -> the camera
    on our 0-based grid (cx, cy minus 1; see the module doc)."""
    values = [v for row in _numbers(path) for v in row]
    if len(values) != 9:
        raise InputFileError(path, f"expected the 9 numbers of K, got {len(values)}")
    K = np.array(values).reshape(3, 3)
    if not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0 or not np.allclose(K[2], (0, 0, 1)):
        raise InputFileError(path, f"not a pinhole K [fx 0 cx; 0 fy cy; 0 0 1]: {K.tolist()}")
    return PinholeCamera(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]) - 1.0, float(K[1, 2]) - 1.0, width, height)


def read_extrinsics(path: Path) -> np.ndarray:
    """An ``extrinsics/*.txt`` -> E (3, 3): its first three rows and columns (the toolbox's
    ``Rtilt(1:3, 1:3)``), checked to be a rotation."""
    rows = _numbers(path)
    if len(rows) < 3 or any(len(r) < 3 for r in rows[:3]):
        raise InputFileError(path, "expected at least 3 rows of 3 numbers (the annotated Rtilt)")
    E = np.array([r[:3] for r in rows[:3]])
    off = float(np.abs(E @ E.T - np.eye(3)).max()) if np.isfinite(E).all() else np.inf
    if not off <= ORTHONORMAL_TOLERANCE or np.linalg.det(E) <= 0:
        raise InputFileError(path, f"not a rotation (|E E' - I| = {off:.2g}): {E.tolist()}")
    return E


def gravity_from_extrinsics(E: np.ndarray) -> np.ndarray:
    """(3,) unit gravity (down) in the OpenCV camera frame from the annotated E (see the module
    doc): the toolbox's world is ``Rtilt @ T_TOOLBOX_CAM @ p_cam`` with z up."""
    E = np.asarray(E, np.float64)
    R_tilt = T_TOOLBOX_CAM @ E @ T_TOOLBOX_CAM.T
    g = (R_tilt @ T_TOOLBOX_CAM).T @ np.array([0.0, 0.0, -1.0])
    return g / np.linalg.norm(g)


def _png_size(path: Path) -> tuple[int, int] | None:
    """(width, height) from a PNG's header, or None where it is not one."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(24)
    except OSError:
        return None
    if len(head) < 24 or head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
        return None
    return struct.unpack(">II", head[16:24])


def _first(folder: Path, suffix: str, last: bool = False) -> Path | None:
    """The first (or last) file of ``folder`` whose name ends with ``suffix``, by name; None if none."""
    try:
        names = sorted(n for n in os.listdir(folder) if n.lower().endswith(suffix))
    except OSError:
        return None
    return folder / names[-1 if last else 0] if names else None


@dataclass(frozen=True)
class SunFrameFiles:
    """The files of one frame folder (None: absent). key: the folder's path under SUNRGBD/
    ("kv1/NYUdata/NYU0001"), the frame's id."""

    key: str
    folder: Path
    rgb: Path | None
    depth: Path | None
    depth_bfx: Path | None
    intrinsics: Path | None
    extrinsics: Path | None
    scene: Path | None

    @classmethod
    def of(cls, key: str, folder: Path) -> SunFrameFiles:
        intrinsics, scene = folder / "intrinsics.txt", folder / "scene.txt"
        return cls(
            key,
            folder,
            _first(folder / "image", ".jpg"),
            _first(folder / "depth", ".png"),
            _first(folder / "depth_bfx", ".png"),
            intrinsics if intrinsics.is_file() else None,
            _first(folder / "extrinsics", ".txt", last=True),
            scene if scene.is_file() else None,
        )

    def needed(self, depth: str) -> dict[str, Path | None]:
        """The files a frame read with ``depth`` ("raw" | "bfx") needs, by name."""
        parts = {"image/*.jpg": self.rgb, "depth/*.png": self.depth}
        if depth == "bfx":
            parts["depth_bfx/*.png"] = self.depth_bfx
        return {**parts, "intrinsics.txt": self.intrinsics, "extrinsics/*.txt": self.extrinsics}

    def image_size(self) -> tuple[int, int] | None:
        return None if self.depth is None else _png_size(self.depth)


def _read_frame(files: SunFrameFiles, depth: str) -> Frame:
    """One frame (Frame's conventions); InputFileError naming the file at fault."""
    absent = [name for name, p in files.needed(depth).items() if p is None]
    if absent:
        raise InputFileError(files.folder, f"no {', '.join(absent)}")
    raw = read_depth_png(files.depth)
    bgr = cv2.imread(str(files.rgb), cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION)  # as MATLAB's imread
    if bgr is None:
        raise InputFileError(files.rgb, "not a readable image")
    if bgr.shape[:2] != raw.shape:
        raise InputFileError(files.rgb, f"image is {bgr.shape[1]}x{bgr.shape[0]}, depth {raw.shape[1]}x{raw.shape[0]}")
    truth = raw
    if depth == "bfx":
        truth = read_depth_png(files.depth_bfx)
        if truth.shape != raw.shape:
            raise InputFileError(files.depth_bfx, f"shape {truth.shape} differs from depth/'s {raw.shape}")
    camera = read_intrinsics(files.intrinsics, raw.shape[1], raw.shape[0])
    gravity = gravity_from_extrinsics(read_extrinsics(files.extrinsics))
    truth, bad = clean_depth(truth)
    try:
        scene = files.scene.read_text(errors="replace").strip() if files.scene is not None else ""
    except OSError as exc:
        raise InputFileError(files.scene, f"cannot read: {exc}") from exc
    return Frame(
        files.key,
        scene,
        rgb_from_bgr(bgr),
        truth,
        truth.copy() if depth == "raw" else clean_depth(raw)[0],
        camera,
        gravity_prior_cam=gravity,
        gravity_prior_rule="sunrgbd_rtilt",
        flags=(Flag.DEPTH_NOT_FINITE,) if bad else (),
    )


@dataclass(frozen=True)
class SunFrames:
    """SUN RGB-D frame folders as a FrameSource (paths only: cheap to send to a worker). depth:
    "raw" (depth/ is the ground truth and the raw depth) or "bfx" (depth_bfx/ the ground truth,
    depth/ the raw). A frame whose files are missing or bad is skipped (FrameError ``bad_file``)."""

    files: tuple[SunFrameFiles, ...]
    depth: str = "raw"

    def frame(self, i: int) -> Frame:
        try:
            return _read_frame(self.files[i], self.depth)
        except InputFileError as exc:
            raise FrameError(self.files[i].key, SkipReason.BAD_FILE, str(exc)) from exc

    def frame_id(self, i: int) -> str:
        return self.files[i].key

    def subset(self, indices: Sequence[int]) -> SunFrames:
        return replace(self, files=tuple(self.files[int(k)] for k in indices))

    def __len__(self) -> int:
        return len(self.files)


# -- the dataset ----------------------------------------------------------------------------------
def frame_key(path: str) -> str | None:
    """A folder's key: its path after "SUNRGBD/" ("/n/fs/sun3d/data/SUNRGBD/kv1/NYUdata/NYU0001/"
    -> "kv1/NYUdata/NYU0001"), None where the path has no "SUNRGBD/"."""
    text = str(path).replace("\\", "/").rstrip("/")
    _, found, rest = text.rpartition("SUNRGBD/")
    return rest if found and rest else None


def find_frame_folders(root: str | os.PathLike) -> list[SunFrameFiles]:
    """Every frame folder under ``root`` (one holding image/ or depth/), sorted by key; what lies
    inside a frame folder is not searched. Keys are paths under SUNRGBD/: the root's own part
    after "SUNRGBD/" (if it lies inside such a folder) and the folder's path under the root."""
    top = Path(root)
    if not top.is_dir():
        raise InputFileError(top, "not a folder (the SUNRGBD root)")
    prefix = frame_key(top.resolve().as_posix())
    found = []
    for here, dirs, _ in os.walk(top):
        if any(d in FRAME_PARTS for d in dirs):
            rel = Path(here).relative_to(top).as_posix()
            key = "/".join(p for p in (prefix, "" if rel == "." else rel) if p) or top.resolve().name
            found.append(SunFrameFiles.of(key, Path(here)))
            dirs.clear()
        else:
            dirs.sort()
    return sorted(found, key=lambda f: f.key)


def read_allsplit(path: str | os.PathLike) -> dict[str, list[str]]:
    """``allsplit.mat`` -> {"train": keys, "test": keys} (frame_key of each ``alltrain`` and
    ``alltest`` entry). InputFileError for a file that is not one."""
    p = Path(path)
    try:
        m = scipy.io.loadmat(p) if p.is_file() else None
    except Exception as exc:  # scipy raises several types for a bad file
        raise InputFileError(p, f"not a readable MATLAB v5 .mat file (SUN RGB-D's allsplit.mat): {exc}") from exc
    if m is None:
        raise InputFileError(p, "file not found")
    out = {}
    for split, var in SPLIT_KEYS.items():
        if var not in m:
            raise InputFileError(
                p, f"variable {var} missing (has: {', '.join(k for k in m if not k.startswith('__'))})"
            )
        cells = np.asarray(m[var], dtype=object).reshape(-1)
        keys = []
        for cell in cells:
            entry = np.asarray(cell).reshape(-1)
            text = str(entry[0]) if entry.size == 1 and isinstance(entry[0], str) else None
            key = None if text is None else frame_key(text)
            if key is None:
                raise InputFileError(p, f"{var} holds {cell!r}, not a path with SUNRGBD/ in it")
            keys.append(key)
        out[split] = keys
    both = set(out["train"]) & set(out["test"])
    if both:
        raise InputFileError(p, f"{len(both)} folder(s) in both alltrain and alltest, e.g. {sorted(both)[0]}")
    return out

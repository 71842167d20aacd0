"""KITTI raw drives: calibration, Velodyne sweeps, images, OXTS, split lists (file formats only).

Layout: ``<base>/<date>/calib_{cam_to_cam,velo_to_cam,imu_to_velo}.txt`` and
``<base>/<date>/<date>_drive_<NNNN>_sync/{image_02/data/*.png, velodyne_points/data/*.bin,
oxts/data/*.txt}``. This reader follows pykitti's raw loader but defends against its traps:

- calibration files are parsed line by line, blank lines allowed, and a malformed line, a
  missing key or a wrong value count names the file and the key (pykitti raises a bare
  ValueError on a blank line);
- frames are addressed by their *file number* (``0000000005``), never by position: pykitti's
  ``len()`` counts timestamps (the fixture drive says 108 while one scan exists) and its
  ``frames=`` indices pick by position, silently taking all files when they do not match;
- the projection into image_02 is P_rect_02 . R_rect_00 . Tr_velo_to_cam, exactly; pykitti's
  ``T_cam2_velo`` keeps only the x part of P_rect_02's fourth column, so ``T_cam2_velo`` here
  uses t = K^-1 P[:, 3] (all three components);
- the image size comes from ``S_rect_02`` (it differs by date), never a constant;
- a ``.bin`` whose size is not a multiple of 16 bytes (4 float32 per point) is refused.
"""

from __future__ import annotations

import gzip
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ...core.frame import Frame, clean_depth, rgb_from_bgr
from ...errors import FrameError, InputFileError, LaserlineError
from ...geometry.camera import PinholeCamera
from ...geometry.gravity import gravity_from_roll_pitch
from ...geometry.velodyne import project_to_depth
from ...quality import SkipReason
from .quality import KittiGravityRule, KittiSkipReason

__all__ = [
    "parse_calib_file",
    "KittiCalib",
    "load_calib",
    "KittiDrive",
    "drive_number",
    "SplitEntry",
    "read_split_file",
    "packaged_split",
    "PACKAGED_SPLITS",
    "read_velodyne_bin",
    "KittiFrameSource",
    "check_kitti_sources",
    "GROUND_TRUTHS",
    "GRAVITY_PRIORS",
    "benchmark_depth_path",
]

_NUMBER = re.compile(r"^[-+0-9.eE\s]+$")


def parse_calib_file(path: str | os.PathLike) -> dict[str, np.ndarray | str]:
    """``key: v1 v2 ...`` lines -> {key: float array} (non-numeric values, e.g. calib_time, as str)."""
    p = Path(path)
    if not p.exists():
        raise InputFileError(p, "calibration file not found")
    out: dict[str, np.ndarray | str] = {}
    for n, line in enumerate(p.read_text(errors="replace").splitlines(), start=1):
        if not line.strip():
            continue
        if ":" not in line:
            raise InputFileError(p, f"line {n} is not 'key: values': {line[:60]!r}")
        key, value = (s.strip() for s in line.split(":", 1))
        if value and _NUMBER.match(value):
            try:
                out[key] = np.array([float(x) for x in value.split()])
            except ValueError as exc:
                raise InputFileError(p, f"line {n} ({key}): {exc}") from exc
        else:
            out[key] = value
    return out


def _get(calib: dict, key: str, count: int, path: Path) -> np.ndarray:
    if key not in calib:
        raise InputFileError(path, f"key {key} missing")
    v = calib[key]
    if isinstance(v, str):
        for token in v.split():
            try:
                float(token)
            except ValueError:
                raise InputFileError(path, f"{key}: {token!r} is not a number") from None
    if not isinstance(v, np.ndarray) or v.size != count:
        raise InputFileError(path, f"{key} has {getattr(v, 'size', 0)} numbers, expected {count}")
    return v


@dataclass(frozen=True)
class KittiCalib:
    """The calibration of one date, for camera 2 (left colour, rectified) and the Velodyne."""

    P_rect_02: np.ndarray  # (3, 4)
    R_rect_00: np.ndarray  # (4, 4)
    T_cam0_velo: np.ndarray  # (4, 4) Tr_velo_to_cam (unrectified camera 0)
    image_size: tuple[int, int]  # (width, height) of rectified image_02, from S_rect_02
    T_velo_imu: np.ndarray = field(default_factory=lambda: np.eye(4))  # calib_imu_to_velo.txt (identity if absent)

    @property
    def P_image02_velo(self) -> np.ndarray:
        """(3, 4) Velodyne point (homogeneous) -> image_02 pixel * depth: P_rect_02 R_rect_00 Tr."""
        return self.P_rect_02 @ self.R_rect_00 @ self.T_cam0_velo

    @property
    def camera(self) -> PinholeCamera:
        return PinholeCamera.from_matrix(self.P_rect_02[:, :3], *self.image_size)

    @property
    def T_cam2_velo(self) -> np.ndarray:
        """(4, 4) Velodyne -> rectified camera 2 frame, with P_rect_02's full translation."""
        K = self.P_rect_02[:, :3]
        T = np.eye(4)
        T[:3, 3] = np.linalg.solve(K, self.P_rect_02[:, 3])
        return T @ self.R_rect_00 @ self.T_cam0_velo


def load_calib(date_dir: str | os.PathLike) -> KittiCalib:
    """Read ``calib_cam_to_cam.txt`` and ``calib_velo_to_cam.txt`` of one date directory."""
    d = Path(date_dir)
    cam_path, velo_path = d / "calib_cam_to_cam.txt", d / "calib_velo_to_cam.txt"
    cam, velo = parse_calib_file(cam_path), parse_calib_file(velo_path)
    P = _get(cam, "P_rect_02", 12, cam_path).reshape(3, 4)
    R_rect = np.eye(4)
    R_rect[:3, :3] = _get(cam, "R_rect_00", 9, cam_path).reshape(3, 3)
    size = _get(cam, "S_rect_02", 2, cam_path)
    T = np.eye(4)
    T[:3, :3] = _get(velo, "R", 9, velo_path).reshape(3, 3)
    T[:3, 3] = _get(velo, "T", 3, velo_path)
    if not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-4):
        raise InputFileError(velo_path, "R is not a rotation matrix")
    T_vi = np.eye(4)
    imu_path = d / "calib_imu_to_velo.txt"
    if imu_path.exists():
        imu = parse_calib_file(imu_path)
        T_vi[:3, :3] = _get(imu, "R", 9, imu_path).reshape(3, 3)
        T_vi[:3, 3] = _get(imu, "T", 3, imu_path)
    return KittiCalib(P, R_rect, T, (int(round(size[0])), int(round(size[1]))), T_vi)


def read_velodyne_bin(path: str | os.PathLike) -> np.ndarray:
    """(N, 4) float32 x, y, z, reflectance of one sweep; refuses a truncated file."""
    p = Path(path)
    if not p.exists():
        raise InputFileError(p, "Velodyne scan not found")
    size = p.stat().st_size
    if size == 0:
        raise InputFileError(p, "empty file (0 bytes): not a Velodyne sweep")
    if size % 16:
        raise InputFileError(p, f"size {size} bytes is not a multiple of 16 (4 float32 per point): truncated?")
    return np.fromfile(p, dtype=np.float32).reshape(-1, 4)


def drive_number(drive: str | int, option: str = "--drive") -> str:
    """A drive's four-digit name ("0001") from 1, "1" or "0001"; LaserlineError naming the option
    for anything else ("abc", "1.5", "-1")."""
    text = str(drive).strip()
    if not re.fullmatch(r"\d{1,4}", text):
        raise LaserlineError(f"{option} {drive!r}: not a drive number (1 to 4 digits, e.g. 1 or 0001)")
    return f"{int(text):04d}"


class KittiDrive:
    """One synced drive, frames addressed by file number. Only the calibration is read eagerly."""

    def __init__(self, base: str | os.PathLike, date: str, drive: str | int) -> None:
        self.base = Path(base)
        self.date = date
        self.drive = drive_number(drive)
        self.date_dir = self.base / date
        self.path = self.date_dir / f"{date}_drive_{self.drive}_sync"
        if not self.date_dir.is_dir():
            raise InputFileError(self.date_dir, "date directory not found")
        if not self.path.is_dir():
            raise InputFileError(self.path, "drive directory not found")
        self.calib = load_calib(self.date_dir)

    def frames(self) -> list[int]:
        """File numbers with a Velodyne scan, sorted."""
        d = self.path / "velodyne_points" / "data"
        return sorted(int(p.stem) for p in d.glob("*.bin")) if d.is_dir() else []

    def velo_path(self, frame: int) -> Path:
        return self.path / "velodyne_points" / "data" / f"{frame:010d}.bin"

    def image_path(self, frame: int) -> Path:
        return self.path / "image_02" / "data" / f"{frame:010d}.png"

    def velo(self, frame: int) -> np.ndarray:
        return read_velodyne_bin(self.velo_path(frame))

    def image(self, frame: int) -> np.ndarray:
        """(H, W, 3) uint8 RGB of image_02; its size must match S_rect_02."""
        p = self.image_path(frame)
        if not p.exists():
            raise InputFileError(p, "image_02 frame not found")
        bgr = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if bgr is None:
            raise InputFileError(p, "not a readable image")
        w, h = self.calib.image_size
        if bgr.shape[:2] != (h, w):
            raise InputFileError(p, f"image is {bgr.shape[1]}x{bgr.shape[0]}, calibration S_rect_02 says {w}x{h}")
        return rgb_from_bgr(bgr)

    def oxts_roll_pitch(self, frame: int) -> tuple[float, float] | None:
        """(roll, pitch) in radians from the frame's OXTS line, or None where there is none."""
        p = self.path / "oxts" / "data" / f"{frame:010d}.txt"
        if not p.exists():
            return None
        values = p.read_text().split()
        if len(values) < 6:
            raise InputFileError(p, f"OXTS line has {len(values)} values, expected 30")
        return float(values[3]), float(values[4])


@dataclass(frozen=True)
class SplitEntry:
    date: str
    drive: str  # "0001"
    frame: int
    side: str  # "l" (image_02) or "r" (image_03)


# the public split lists shipped in the package (split_lists/README.md names their source): --split NAME
PACKAGED_SPLITS = {
    "eigen-train": "eigen_train_files.txt.gz",
    "eigen-test": "eigen_test_files.txt",
    "eigen-benchmark": "eigen_benchmark_test_files.txt",
}


def packaged_split(name: str) -> Path:
    """The file of a split list shipped with laserline (PACKAGED_SPLITS), by its name."""
    if name not in PACKAGED_SPLITS:
        raise LaserlineError(f"unknown split {name!r}; the packaged ones: {', '.join(PACKAGED_SPLITS)}")
    return Path(__file__).with_name("split_lists") / PACKAGED_SPLITS[name]


def read_split_file(path: str | os.PathLike) -> list[SplitEntry]:
    """A monodepth2 split list: ``<date>/<date>_drive_<NNNN>_sync <frame> <l|r>`` per line (a
    ``.gz`` file is read through gzip)."""
    p = Path(path)
    if not p.exists():
        raise InputFileError(p, "split file not found")
    try:
        text = gzip.decompress(p.read_bytes()).decode() if p.suffix == ".gz" else p.read_text()
    except (OSError, EOFError, UnicodeDecodeError) as exc:
        raise InputFileError(p, f"not a readable split list ({exc})") from None
    out = []
    for n, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        parts = line.split()
        m = re.match(r"^(\d{4}_\d{2}_\d{2})/\1_drive_(\d{4})_sync$", parts[0]) if parts else None
        if m is None or len(parts) != 3 or parts[2] not in ("l", "r") or not parts[1].isdigit():
            raise InputFileError(p, f"line {n} is not '<date>/<date>_drive_NNNN_sync <frame> <l|r>': {line[:80]!r}")
        out.append(SplitEntry(m.group(1), m.group(2), int(parts[1]), parts[2]))
    return out


def benchmark_depth_path(benchmark_dir: str | os.PathLike, date: str, drive: str, frame: int) -> Path:
    """The official depth benchmark's map of a frame: ``<dir>/<date>_drive_<NNNN>_sync/proj_depth/
    groundtruth/image_02/<frame>.png`` (uint16, metres = value / 256, 0 = invalid)."""
    return (
        Path(benchmark_dir)
        / f"{date}_drive_{drive}_sync"
        / "proj_depth"
        / "groundtruth"
        / "image_02"
        / f"{frame:010d}.png"
    )


GROUND_TRUTHS = ("velodyne", "benchmark")  # the projected sweep, or the official depth benchmark's maps
GRAVITY_PRIORS = (KittiGravityRule.VELODYNE.value, KittiGravityRule.OXTS.value)


def check_kitti_sources(gt: str, benchmark_dir: str | os.PathLike | None, gravity: str) -> None:
    """ValueError naming the option for a ground truth or gravity prior KittiFrameSource cannot give."""
    if gt not in GROUND_TRUTHS:
        raise ValueError(f"--gt must be one of {', '.join(GROUND_TRUTHS)}, got {gt!r}")
    if gt == "benchmark" and not benchmark_dir:
        raise ValueError("--gt benchmark needs --benchmark-dir (the data_depth_annotated train or val folder)")
    if gravity not in GRAVITY_PRIORS:
        raise ValueError(f"--gravity must be one of {', '.join(GRAVITY_PRIORS)}, got {gravity!r}")


class KittiFrameSource:
    """KITTI raw frames (date, drive, file number) of image_02 as a FrameSource.

    Each frame carries the Velodyne sweep as its laser (``laser_points`` (N, 3) in the Velodyne
    frame, ``T_cam_laser`` = T_cam2_velo), the sweep projected into image_02 as raw depth
    (P_rect_02 R_rect_00 Tr_velo_to_cam, nearest point per pixel), the ground truth (that
    projection, or with ``gt="benchmark"`` the official map under ``benchmark_dir``), and the
    gravity prior: the Velodyne's -z (``gravity="velodyne"``), corrected by the frame's OXTS roll
    and pitch with ``gravity="oxts"``. A frame with a bad or missing file raises FrameError.
    """

    def __init__(
        self,
        base: str | os.PathLike,
        frames: Sequence[tuple[str, str, int]],
        gt: str = "velodyne",
        benchmark_dir: str | os.PathLike | None = None,
        gravity: str = "velodyne",
    ) -> None:
        check_kitti_sources(gt, benchmark_dir, gravity)
        self.base = str(base)
        self.frames = [(str(d), drive_number(v), int(f)) for d, v, f in frames]
        self.gt, self.benchmark_dir, self.gravity = gt, None if benchmark_dir is None else str(benchmark_dir), gravity
        self._drives: dict[tuple[str, str], KittiDrive] = {}

    def __len__(self) -> int:
        return len(self.frames)

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_drives": {}}

    def frame_id(self, i: int) -> str:
        date, drive, frame = self.frames[i]
        return f"{date}/{drive}/{frame:010d}"

    def drive_of(self, i: int) -> str:
        date, drive, _ = self.frames[i]
        return f"{date}_drive_{drive}"

    def subset(self, indices: Sequence[int]) -> KittiFrameSource:
        sub = KittiFrameSource(
            self.base, [self.frames[int(i)] for i in indices], self.gt, self.benchmark_dir, self.gravity
        )
        sub._drives = self._drives
        return sub

    def input_files(self) -> dict[str, Path]:
        """Every file the frames read, label -> path (the label: the path under the base, or under
        ``benchmark/`` for the official maps): each date's calibration, and per frame the Velodyne
        sweep, image_02, its OXTS line (``gravity="oxts"``) and benchmark map (``gt="benchmark"``)."""
        base = Path(self.base)
        files: dict[str, Path] = {}
        for date in sorted({d for d, _, _ in self.frames}):
            for name in ("calib_cam_to_cam.txt", "calib_velo_to_cam.txt", "calib_imu_to_velo.txt"):
                files[f"{date}/{name}"] = base / date / name
        for i, (date, drive, frame) in enumerate(self.frames):
            d = self.drive(i)
            parts = [d.velo_path(frame), d.image_path(frame)]
            if self.gravity == KittiGravityRule.OXTS:
                parts.append(d.path / "oxts" / "data" / f"{frame:010d}.txt")
            for part in parts:
                files[part.relative_to(base).as_posix()] = part
            if self.gt == "benchmark":
                bench = benchmark_depth_path(self.benchmark_dir, date, drive, frame)
                files["benchmark/" + bench.relative_to(Path(self.benchmark_dir)).as_posix()] = bench
        return files

    def drive(self, i: int) -> KittiDrive:
        date, drive, _ = self.frames[i]
        if (date, drive) not in self._drives:
            self._drives[(date, drive)] = KittiDrive(self.base, date, drive)
        return self._drives[(date, drive)]

    def frame(self, i: int) -> Frame:
        date, drive_name, frame = self.frames[i]
        fid = self.frame_id(i)
        d = self.drive(i)
        try:
            velo = d.velo(frame)
            rgb = d.image(frame)
        except InputFileError as exc:
            raise FrameError(fid, SkipReason.BAD_FILE, str(exc)) from exc
        W, H = d.calib.image_size
        # x, y, z of the (N, 4) sweep: the whole array cast at once, then viewed (casting the three
        # columns alone is a strided loop, seven times slower); BLAS takes the view as it is
        points = velo.astype(np.float64)[:, :3]
        raw, _ = clean_depth(project_to_depth(points, d.calib.P_image02_velo, W, H))
        if self.gt == "benchmark":
            depth = self._benchmark_depth(fid, date, drive_name, frame, W, H)
        else:
            depth = raw
        return Frame(
            fid,
            self.drive_of(i),
            rgb,
            depth,
            raw,
            d.calib.camera,
            gravity_prior_cam=self._gravity_cam(d, fid, frame),
            gravity_prior_rule=self.gravity,
            laser_points=points,
            T_cam_laser=d.calib.T_cam2_velo,
        )

    def _benchmark_depth(self, fid: str, date: str, drive: str, frame: int, W: int, H: int) -> np.ndarray:
        p = benchmark_depth_path(self.benchmark_dir, date, drive, frame)
        if not p.exists():
            raise FrameError(fid, KittiSkipReason.NO_BENCHMARK_GT, f"{p}: no official ground truth for this frame")
        png = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if png is None or png.dtype != np.uint16 or png.shape != (H, W):
            raise FrameError(fid, KittiSkipReason.BAD_BENCHMARK_GT, f"{p}: expected a {W}x{H} uint16 PNG")
        return png.astype(np.float32) / 256.0

    def _gravity_cam(self, d: KittiDrive, fid: str, frame: int) -> np.ndarray:
        """Unit gravity in camera 2: the Velodyne's -z, or with OXTS the IMU's level through calib_imu_to_velo."""
        g_velo = np.array([0.0, 0.0, -1.0])
        if self.gravity == KittiGravityRule.OXTS:
            rp = d.oxts_roll_pitch(frame)
            if rp is None:
                raise FrameError(fid, KittiSkipReason.NO_OXTS, "--gravity oxts but the frame has no OXTS file")
            g_velo = d.calib.T_velo_imu[:3, :3] @ gravity_from_roll_pitch(*rp)
        g = d.calib.T_cam2_velo[:3, :3] @ g_velo
        return g / np.linalg.norm(g)

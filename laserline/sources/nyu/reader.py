"""NYU Depth V2 labeled set: ``nyu_depth_v2_labeled.mat`` (MATLAB v7.3 = HDF5) and ``splits.mat``.

MATLAB stores arrays column-major, so h5py sees every axis reversed: the MATLAB 480x640x3xN
``images`` is an h5py (N, 3, 640, 480) dataset and frame i is ``images[i].T`` -> (480, 640, 3).
A plain transpose, never ``rot90`` (which would mirror the image). ``depths``/``rawDepths`` are
(N, 640, 480) float32 metres (raw 0 = no Kinect return), ``accelData`` (4, N), and ``scenes``/
``sceneTypes`` are cell arrays: references to uint16 character arrays under ``#refs#``.
The writer here produces the same layout, for the synthetic sets the tests run on.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import cv2
import h5py
import numpy as np
import scipy.io

from ...core.frame import Frame, clean_depth
from ...errors import InputFileError
from ...geometry.camera import NYU_COLOR_CAMERA, PinholeCamera
from ...outputs import atomic_write, temporary_name
from ...quality import Flag

__all__ = [
    "NyuLabeled",
    "read_nyu_splits",
    "write_nyu_splits",
    "write_labeled_mat",
    "NYU_COLOR_CAMERA",
    "NYU_MAX_DEPTH_M",
]

NYU_MAX_DEPTH_M = 10.0
_MATLAB_HEADER = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Thu Jan  1 00:00:00 2026 HDF5 schema 1.00 ."


class NyuLabeled:
    """Lazy reader of ``nyu_depth_v2_labeled.mat`` (a FrameSource): validated on open, one frame
    read at a time. ``frame(i)`` takes a 0-based index; the frame id is NYU's own 1-based number.

    The HDF5 handle is opened on first use in each process, so an instance can be sent to worker
    processes before any frame is read. ``subset(indices)`` narrows it to some frames.
    """

    REQUIRED = ("images", "depths")

    def __init__(self, path: str | os.PathLike, camera: PinholeCamera = NYU_COLOR_CAMERA) -> None:
        self.path = Path(path)
        self.camera = camera
        self._file: h5py.File | None = None
        self._pid: int | None = None
        self._validate()
        self.indices = np.arange(self._n)  # the frames this source serves, in order

    # -- validation ---------------------------------------------------------------------------
    def _validate(self) -> None:
        p = self.path
        if not p.exists():
            raise InputFileError(p, "file not found")
        if not p.is_file():
            raise InputFileError(p, "not a file")
        if not h5py.is_hdf5(p):
            with open(p, "rb") as fh:
                head = fh.read(128)
            kind = "a MATLAB v5 .mat (read it with scipy.io)" if head.startswith(b"MATLAB 5.0") else "not HDF5"
            raise InputFileError(p, f"not a MATLAB v7.3 (HDF5) .mat file: {kind}; expected nyu_depth_v2_labeled.mat")
        try:
            with h5py.File(p, "r") as f:
                missing = [k for k in self.REQUIRED if k not in f]
                if missing:
                    raise InputFileError(
                        p, f"variable(s) {', '.join(missing)} missing (has: {', '.join(sorted(f.keys()))})"
                    )
                images, depths = f["images"], f["depths"]
                if images.ndim != 4 or images.shape[1] != 3:
                    raise InputFileError(p, f"'images' has shape {images.shape}, expected (N, 3, W, H)")
                n, _, w, h = images.shape
                if depths.shape != (n, w, h):
                    raise InputFileError(
                        p, f"'depths' has shape {depths.shape}, expected {(n, w, h)} to match 'images'"
                    )
                self.has_raw = "rawDepths" in f
                if self.has_raw and f["rawDepths"].shape != (n, w, h):
                    raise InputFileError(p, f"'rawDepths' has shape {f['rawDepths'].shape}, expected {(n, w, h)}")
                if "accelData" in f and f["accelData"].shape != (4, n):
                    raise InputFileError(p, f"'accelData' has shape {f['accelData'].shape}, expected {(4, n)}")
                for key in ("scenes", "sceneTypes"):
                    if key in f and f[key].size != n:
                        raise InputFileError(p, f"'{key}' has {f[key].size} entries, expected {n}")
                self._n, self.width, self.height = int(n), int(w), int(h)
        except OSError as exc:
            raise InputFileError(p, f"corrupt HDF5 file: {exc}") from exc
        if (self.width, self.height) != (self.camera.width, self.camera.height):
            raise InputFileError(
                p, f"frames are {self.width}x{self.height} but the camera is {self.camera.width}x{self.camera.height}"
            )

    # -- access --------------------------------------------------------------------------------
    def _h5(self) -> h5py.File:
        if self._file is None or self._pid != os.getpid():
            self._file = h5py.File(self.path, "r")
            self._pid = os.getpid()
            self._cached = {}  # datasets and cell references looked up once per open file
        return self._file

    def _dataset(self, key: str) -> h5py.Dataset:
        f = self._h5()
        if key not in self._cached:
            self._cached[key] = f[key]
        return self._cached[key]

    def __len__(self) -> int:
        return len(self.indices)

    def subset(self, indices: Sequence[int]) -> NyuLabeled:
        """A source of frames ``indices`` of this one (no file is opened)."""
        sub = object.__new__(NyuLabeled)
        sub.__dict__.update(self.__getstate__())
        sub.indices = self.indices[np.asarray(indices, dtype=np.int64)]
        return sub

    def frame_id(self, i: int) -> str:
        return f"{int(self.indices[i]) + 1:05d}"  # NYU's own 1-based numbering

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_file"] = None
        state["_cached"] = {}
        return state

    def scene(self, i: int) -> str:
        """The scene name of frame i (e.g. "bedroom_0001"), "" where the file has none."""
        return self._cell_string("scenes", int(self.indices[i]))

    def scene_type(self, i: int) -> str:
        return self._cell_string("sceneTypes", int(self.indices[i]))

    def scene_names(self) -> list[str]:
        """The scene of every frame of this source, in order."""
        return [self.scene(i) for i in range(len(self))]

    def accel(self, i: int) -> np.ndarray:
        """(4,) the ``accelData`` row of frame i (NaN where the file has none)."""
        f = self._h5()
        return f["accelData"][:, int(self.indices[i])].astype(np.float64) if "accelData" in f else np.full(4, np.nan)

    def _cell_string(self, key: str, i: int) -> str:
        f = self._h5()
        if key not in f:
            return ""
        refs_key = f"{key}:refs"
        if refs_key not in self._cached:
            self._cached[refs_key] = f[key][()].reshape(-1)  # every frame's reference, read once
        ref = self._cached[refs_key][i]
        chars = np.asarray(f[ref][()]).reshape(-1)
        return "".join(map(chr, chars.astype(np.int64)))

    def frame(self, i: int) -> Frame:
        """Frame i of this source. Raises IndexError outside 0..len-1 and InputFileError on a bad read.

        NaN, inf and negative depths become 0 (missing), flagged ``depth_not_finite``."""
        if not 0 <= i < len(self):
            raise IndexError(f"{self.path}: frame index {i} outside 0..{len(self) - 1}")
        k = int(self.indices[i])
        self._h5()  # the file opened (and checked) before its datasets are read
        try:
            rgb = matlab_image(self._dataset("images")[k])  # (H, W, 3)
            depth = matlab_image(self._dataset("depths")[k])
            raw = matlab_image(self._dataset("rawDepths")[k]) if self.has_raw else depth
        except (OSError, KeyError) as exc:
            raise InputFileError(self.path, f"cannot read frame {k}: {exc}") from exc
        if rgb.dtype != np.uint8:
            raise InputFileError(self.path, f"'images' has dtype {rgb.dtype}, expected uint8")
        depth, bad = clean_depth(depth)
        raw, bad_raw = clean_depth(raw)
        flags = (Flag.DEPTH_NOT_FINITE,) if bad or bad_raw else ()
        return Frame(
            self.frame_id(i), self.scene(i), rgb, depth, raw if self.has_raw else depth.copy(), self.camera, flags=flags
        )

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


# the element types cv2.transpose takes (numpy's own transposed copy is a strided loop: 1.8 ms
# against 0.09 for NYU's 640x480 colour image)
_CV_TRANSPOSE_TYPES = {np.dtype(t) for t in (np.uint8, np.int8, np.uint16, np.int16, np.int32, np.float32, np.float64)}


def matlab_image(stored: np.ndarray) -> np.ndarray:
    """An image as MATLAB's v7.3 file stores it, (W, H) or (C, W, H) (the axes reversed), as a
    C-ordered (H, W) or (H, W, C) array in new memory: ``np.ascontiguousarray(stored.T)``'s
    values, transposed by OpenCV where it takes the element type."""
    a = np.asarray(stored)
    if (
        a.size == 0
        or a.dtype not in _CV_TRANSPOSE_TYPES
        or a.ndim not in (2, 3)
        or (a.ndim == 3 and not 1 <= a.shape[0] <= 4)
    ):
        return np.ascontiguousarray(a.T)
    if a.ndim == 2:
        return cv2.transpose(np.ascontiguousarray(a))
    return cv2.merge([cv2.transpose(np.ascontiguousarray(c)) for c in a]).reshape(a.shape[2], a.shape[1], a.shape[0])


def read_nyu_splits(path: str | os.PathLike, n_frames: int | None = None) -> dict[str, np.ndarray]:
    """``splits.mat`` -> {"train": 0-based indices, "test": 0-based indices}, sorted.

    The file holds 1-based ``trainNdxs`` and ``testNdxs``; they are checked to be within
    1..n_frames (when given), each index listed once (a repeat would prepare, predict and score
    that frame twice) and the two disjoint.
    """
    p = Path(path)
    if not p.exists():
        raise InputFileError(p, "file not found")
    try:
        m = scipy.io.loadmat(p)
    except Exception as exc:  # scipy raises several types for a bad file
        raise InputFileError(p, f"not a readable MATLAB .mat file: {exc}") from exc
    out = {}
    for name, key in (("train", "trainNdxs"), ("test", "testNdxs")):
        if key not in m:
            raise InputFileError(p, f"variable {key} missing")
        idx = np.asarray(m[key]).astype(np.int64).reshape(-1)
        if idx.size and idx.min() < 1:
            raise InputFileError(p, f"{key} holds index {idx.min()}; indices are 1-based")
        if n_frames is not None and idx.size and idx.max() > n_frames:
            raise InputFileError(p, f"{key} holds index {idx.max()} but the labeled set has {n_frames} frames")
        values, counts = np.unique(idx, return_counts=True)
        repeated = values[counts > 1]
        if repeated.size:
            listed = ", ".join(f"{v} ({c} times)" for v, c in zip(repeated[:10], counts[counts > 1][:10]))
            raise InputFileError(
                p,
                f"{key} repeats index(es) {listed}"
                + (f" and {repeated.size - 10} more" if repeated.size > 10 else "")
                + ": each frame may be listed once",
            )
        out[name] = np.sort(idx - 1)
    if np.intersect1d(out["train"], out["test"]).size:
        raise InputFileError(p, "trainNdxs and testNdxs overlap")
    return out


def write_nyu_splits(path: str | os.PathLike, train0: np.ndarray, test0: np.ndarray) -> None:
    """Write 0-based train/test indices as NYU's 1-based uint16 ``splits.mat`` (MATLAB v5)."""
    with atomic_write(path) as tmp:
        scipy.io.savemat(
            tmp,
            {
                "trainNdxs": (np.asarray(train0, np.int64) + 1).astype(np.uint16).reshape(-1, 1),
                "testNdxs": (np.asarray(test0, np.int64) + 1).astype(np.uint16).reshape(-1, 1),
            },
            format="5",
        )


def _cellstr(f: h5py.File, name: str, strings: list[str]) -> None:
    refs_group = f.require_group("#refs#")
    refs = np.empty((1, len(strings)), dtype=h5py.ref_dtype)
    for k, s in enumerate(strings):
        d = refs_group.create_dataset(
            f"{name}_{k}", data=np.array([[ord(c)] for c in s] or [[0]], np.uint16)
        )  # MATLAB 1xL char -> h5py (L, 1)
        d.attrs["MATLAB_class"] = np.bytes_("char")
        d.attrs["MATLAB_int_decode"] = np.int32(2)
        refs[0, k] = d.ref
    ds = f.create_dataset(name, data=refs, dtype=h5py.ref_dtype)
    ds.attrs["MATLAB_class"] = np.bytes_("cell")


class LabeledMatWriter:
    """Writes a ``nyu_depth_v2_labeled.mat`` frame by frame (MATLAB v7.3 layout, see the module doc)."""

    def __init__(self, path: str | os.PathLike, n_frames: int, width: int = 640, height: int = 480) -> None:
        self.path = Path(path)
        self._tmp = temporary_name(self.path)  # renamed to path by close()
        self._f = h5py.File(self._tmp, "w", userblock_size=512, libver="earliest")
        self.n = n_frames
        f = self._f
        self._images = f.create_dataset("images", (n_frames, 3, width, height), np.uint8, chunks=(1, 3, width, height))
        self._depths = f.create_dataset("depths", (n_frames, width, height), np.float32, chunks=(1, width, height))
        self._raw = f.create_dataset("rawDepths", (n_frames, width, height), np.float32, chunks=(1, width, height))
        self._accel = f.create_dataset("accelData", (4, n_frames), np.float32)
        for ds, cls in (
            (self._images, "uint8"),
            (self._depths, "single"),
            (self._raw, "single"),
            (self._accel, "single"),
        ):
            ds.attrs["MATLAB_class"] = np.bytes_(cls)
        self.scenes: list[str] = [""] * n_frames
        self.scene_types: list[str] = [""] * n_frames

    def write(
        self,
        i: int,
        rgb: np.ndarray,
        depth_m: np.ndarray,
        raw_depth_m: np.ndarray,
        accel: np.ndarray,
        scene: str,
        scene_type: str,
    ) -> None:
        self._images[i] = np.asarray(rgb, np.uint8).T
        self._depths[i] = np.asarray(depth_m, np.float32).T
        self._raw[i] = np.asarray(raw_depth_m, np.float32).T
        self._accel[:, i] = np.asarray(accel, np.float32)
        self.scenes[i] = scene
        self.scene_types[i] = scene_type

    def close(self) -> None:
        _cellstr(self._f, "scenes", self.scenes)
        _cellstr(self._f, "sceneTypes", self.scene_types)
        self._f.close()
        with open(self._tmp, "r+b") as fh:  # MATLAB's 128-byte header inside the 512-byte user block
            fh.write(_MATLAB_HEADER.ljust(116, b" ") + b"\x00" * 8 + b"\x00\x02" + b"IM")
        os.replace(self._tmp, self.path)


def write_labeled_mat(path: str | os.PathLike, frames: list[dict]) -> None:
    """Write frames (dicts with rgb, depth_m, raw_depth_m, accel, scene, scene_type) as a labeled .mat."""
    h, w = frames[0]["depth_m"].shape
    writer = LabeledMatWriter(path, len(frames), w, h)
    for i, fr in enumerate(frames):
        writer.write(i, fr["rgb"], fr["depth_m"], fr["raw_depth_m"], fr["accel"], fr["scene"], fr["scene_type"])
    writer.close()

"""Writing outputs safely: directories that say why they cannot be made, image writes that are
checked, and no empty output directory left behind by a command that failed."""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import numpy as np

from .errors import LaserlineError, OutputDirectoryError

__all__ = ["make_output_dir", "removed_if_failed", "write_image"]

# files a job may leave in an otherwise empty output directory (its lock)
_HOUSEKEEPING = (".laserline.lock", ".laserline.lock.holder")


def make_output_dir(path: str | os.PathLike, option: str = "--out") -> bool:
    """Create ``path`` (and its parents); True if it did not exist. OutputDirectoryError naming
    the option and the reason where it cannot be a directory (a file there or above it, no
    permission, a read-only or full file system)."""
    p = Path(path)
    if p.is_dir():
        return False
    existed = p.exists()
    try:
        p.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise OutputDirectoryError(f"{option} {p}: exists and is not a directory") from None
    except NotADirectoryError:
        raise OutputDirectoryError(f"{option} {p}: a part of the path above it is a file, not a directory") from None
    except OSError as exc:
        raise OutputDirectoryError(f"{option} {p}: cannot create it: {exc.strerror or exc}") from None
    return not existed


@contextmanager
def removed_if_failed(path: str | os.PathLike, created: bool) -> Iterator[None]:
    """If the block fails and ``path`` was ``created`` for it, remove it again where nothing but
    empty folders and the job's lock files are in it (never anything a user or an earlier run
    put there)."""
    try:
        yield
    except BaseException:
        if created:
            _remove_empty_tree(Path(path))
        raise


def _remove_empty_tree(root: Path) -> None:
    if not root.is_dir():
        return
    for d in sorted((p for p in root.rglob("*") if p.is_dir()), key=lambda p: len(p.parts), reverse=True):
        if not any(d.iterdir()):
            d.rmdir()
    left = [p.name for p in root.iterdir()]
    if all(name in _HOUSEKEEPING for name in left):
        for name in left:
            (root / name).unlink()
        root.rmdir()


def write_image(path: str | os.PathLike, image: np.ndarray) -> Path:
    """Write an image with OpenCV (format from the suffix; colour images in BGR order) and check
    that it was written: LaserlineError naming the path otherwise (a full disk, no permission,
    a folder in the way)."""
    import cv2

    path = Path(path)
    try:
        ok = cv2.imwrite(str(path), image)
    except cv2.error as exc:
        raise LaserlineError(f"{path}: cannot write the image: {exc}") from None
    if not ok or not path.is_file() or path.stat().st_size == 0:
        raise LaserlineError(f"{path}: the image could not be written (disk full, no permission, or not a writable path)")
    return path

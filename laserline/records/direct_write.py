"""Write a new file's bytes to disk, synced, past the page cache where the file system allows.

A shard is written once and read much later: copying it into the page cache first only costs
the writer CPU (measured on the 2-core VM with ``python benchmarks/direct_write.py``: 355-457 ms
of CPU per 34 MB file through the page cache once memory had filled with earlier files, 8-9 ms
with O_DIRECT, fsync included) and evicts the user's other cached files. Large files are therefore
written with O_DIRECT from a page-aligned buffer (the
last block padded, then the file truncated to its true length); where the file system or the
platform has no O_DIRECT (macOS, Windows), or refuses it (EINVAL or EOPNOTSUPP at the open or
the first write: some FUSE and network file systems, older tmpfs), the same bytes are written
through the page cache. Either way the file holds exactly ``data`` and is fsynced before the
call returns.
"""

from __future__ import annotations

import errno
import io
import mmap
import os
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["write_new_file_synced", "DIRECT_MIN_BYTES", "MemoryFile", "memory_file"]

DIRECT_MIN_BYTES = 1 << 20  # smaller files (manifests, CSVs) go through the page cache
_ALIGN = 1 << 12  # O_DIRECT's alignment of buffer, offset and length: 4096 covers 512-byte and 4K sectors
_buffer: mmap.mmap | None = None  # one page-aligned buffer per process, grown to the largest file
_buffer_lock = threading.Lock()
# A refusal of O_DIRECT: at open (EINVAL on Linux), or at the first write of an alignment or a
# file system it does not support.
_REFUSED = {errno.EINVAL, getattr(errno, "EOPNOTSUPP", errno.EINVAL), getattr(errno, "ENOTSUP", errno.EINVAL)}


def _anonymous_map(size: int) -> mmap.mmap:
    """A page-aligned anonymous map of size bytes, private to this process (a forked child gets
    a copy-on-write copy, never the same pages)."""
    if hasattr(mmap, "MAP_PRIVATE"):
        return mmap.mmap(-1, size, flags=mmap.MAP_PRIVATE | getattr(mmap, "MAP_ANONYMOUS", 0))
    return mmap.mmap(-1, size)


class MemoryFile(io.RawIOBase):
    """A growable in-memory binary file on a page-aligned anonymous map (what h5py's fileobj
    driver builds a shard in): kept and reused by ``memory_file``, so its pages are faulted in
    once per process rather than once per shard, and written to disk by
    ``write_new_file_synced`` straight from its own pages."""

    def __init__(self, capacity: int = 1 << 24) -> None:
        super().__init__()
        self._map = _anonymous_map(max(_ALIGN, -(-capacity // _ALIGN) * _ALIGN))
        self._size = 0
        self._pos = 0

    def readable(self) -> bool:
        return True

    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def tell(self) -> int:
        return self._pos

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        base = {io.SEEK_SET: 0, io.SEEK_CUR: self._pos, io.SEEK_END: self._size}[whence]
        if base + offset < 0:
            raise ValueError(f"negative seek position {base + offset}")
        self._pos = base + offset
        return self._pos

    def readinto(self, b) -> int:
        n = max(0, min(len(b), self._size - self._pos))
        b[:n] = self._map[self._pos : self._pos + n]
        self._pos += n
        return n

    def write(self, b) -> int:
        data = memoryview(b).cast("B")
        end = self._pos + len(data)
        self._reserve(end)
        if self._pos > self._size:  # a write past the end: the gap reads as zeros
            self._map[self._size : self._pos] = bytes(self._pos - self._size)
        self._map[self._pos : end] = data
        self._pos = end
        self._size = max(self._size, end)
        return len(data)

    def truncate(self, size: int | None = None) -> int:
        """Shorten to ``size`` (default: the position); as io.BytesIO, a larger size leaves the
        file as it is (what h5py's fileobj driver was written against)."""
        size = self._pos if size is None else size
        if size < 0:
            raise ValueError(f"negative size {size}")
        self._size = min(self._size, size)
        return size

    def clear(self) -> None:
        """Empty it (its pages stay mapped, for the next file)."""
        self._size = self._pos = 0

    def getbuffer(self) -> memoryview:
        """The file's bytes, without a copy (valid until it is written to or cleared)."""
        return memoryview(self._map)[: self._size]

    def __len__(self) -> int:
        return self._size

    def _reserve(self, size: int) -> None:
        """Room for ``size`` bytes and the zero padding of the last O_DIRECT block."""
        need = -(-size // _ALIGN) * _ALIGN
        if need > len(self._map):
            grown = _anonymous_map(max(need, len(self._map) * 2))
            with memoryview(self._map) as old:
                grown[: self._size] = old[: self._size]
            self._map = grown  # the old map is unmapped when nothing refers to it (no close: a view may live on)

    def close(self) -> None:  # the map is kept for reuse: see memory_file
        super().close()


_spare: list[MemoryFile] = []  # this process's MemoryFiles not in use
_spare_lock = threading.Lock()


def _forget_in_child() -> None:
    """A forked child starts with no spare MemoryFile of its own (not its parent's, in use or not)."""
    global _spare, _spare_lock, _buffer, _buffer_lock
    _spare, _spare_lock, _buffer, _buffer_lock = [], threading.Lock(), None, threading.Lock()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_in_child)


@contextmanager
def memory_file() -> Iterator[MemoryFile]:
    """An empty MemoryFile of this process, returned for reuse when the block ends."""
    with _spare_lock:
        mf = _spare.pop() if _spare else None
    if mf is None:
        mf = MemoryFile()
    mf.clear()
    try:
        yield mf
    finally:
        mf.clear()
        with _spare_lock:
            _spare.append(mf)


def write_new_file_synced(path: str | os.PathLike, data: bytes | bytearray | memoryview | MemoryFile) -> None:
    """Create (or truncate) ``path``, write ``data`` (bytes, or a MemoryFile's contents) and
    fsync it; OSError on any failure (a full disk, a short write). Uses O_DIRECT for files of at
    least DIRECT_MIN_BYTES where allowed."""
    path = Path(path)
    if len(data) >= DIRECT_MIN_BYTES and hasattr(os, "O_DIRECT") and _write_direct(path, data):
        return
    with data.getbuffer() if isinstance(data, MemoryFile) else memoryview(data) as view, open(path, "wb") as fh:
        written = fh.write(view)
        if written != len(view):  # a buffered write raises rather than writing less; checked all the same
            raise OSError(errno.EIO, f"wrote {written} of {len(view)} bytes", str(path))
        fh.flush()
        os.fsync(fh.fileno())


def _write_direct(path: Path, data) -> bool:
    """O_DIRECT write of data to path; False (nothing kept) where the file system refuses O_DIRECT."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_DIRECT | getattr(os, "O_CLOEXEC", 0), 0o666)
    except OSError as exc:
        if exc.errno in _REFUSED:  # no O_DIRECT on this file system (some FUSE and network ones)
            return False
        raise
    n = len(data)
    padded = -(-n // _ALIGN) * _ALIGN
    try:
        with _buffer_lock:
            if isinstance(data, MemoryFile):  # its own pages, page-aligned, with room for the padding
                buf = data._map
            else:
                buf = _aligned_buffer(padded)
                buf[:n] = data
            buf[n:padded] = bytes(padded - n)
            view = memoryview(buf)[:padded]
            offset = 0
            try:
                while offset < n:
                    if offset % _ALIGN:  # a short write left an unaligned offset: the rest buffered
                        with view[offset:n] as rest:
                            _write_rest(rest, offset, path)
                        break
                    written = os.write(fd, view[offset:])
                    if written <= 0:
                        raise OSError(errno.EIO, f"short write at byte {offset} of {n}", str(path))
                    offset += written
            except OSError as exc:
                if exc.errno in _REFUSED and offset == 0:  # an alignment or a file system that refuses it
                    return False
                raise
            finally:
                view.release()
        os.ftruncate(fd, n)
        os.fsync(fd)
    finally:
        os.close(fd)
    return True


def _write_rest(rest: memoryview, offset: int, path: Path) -> None:
    """Write ``rest`` at ``offset`` of the file at ``path`` through a second, buffered descriptor
    (O_DIRECT cannot continue from an unaligned offset); a retry that fails raises its error
    (a full disk: ENOSPC, a file-size limit: EFBIG)."""
    done = 0
    with open(path, "r+b") as fh:
        fh.seek(offset)
        while done < len(rest):
            with rest[done:] as left:
                written = fh.write(left)
            if not written:
                raise OSError(errno.EIO, f"short write at byte {offset + done}", str(path))
            done += written
        fh.flush()


def _aligned_buffer(size: int) -> mmap.mmap:
    """The process's page-aligned buffer of at least ``size`` bytes (kept, so that its pages are
    not faulted in again for every file)."""
    global _buffer
    if _buffer is None or len(_buffer) < size:
        _buffer = _anonymous_map(max(size + size // 4, 1 << 24))  # (the old one unmapped when unreferenced)
    return _buffer

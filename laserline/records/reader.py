"""Read a record set: lazy per-process HDF5 handles, checksums verified on request."""

from __future__ import annotations

import os
from pathlib import Path

import h5py
import hdf5plugin  # noqa: F401  (registers the Blosc and Zstandard filters the shards are compressed with)
import numpy as np

from ..errors import InputFileError
from ..geometry.reference import ReferenceSpec
from .manifest import Manifest, ShardEntry, file_sha256
from .schema import Sample, split_column_name

__all__ = ["RecordSet"]


class RecordSet:
    """A record set on disk. ``len()`` samples; ``sample(i)`` a typed Sample, ``row(i, keys)`` some
    of its columns as a dict of arrays; ``manifest`` the typed Manifest; ``verify()``
    checks every shard's sha256 against the manifest. Shard files are opened on first use in
    each process (safe to hand to DataLoader workers), and an overlay set (another laser height)
    can be layered over its base with ``RecordSet(base, overlay=dir)``."""

    def __init__(self, directory: str | os.PathLike, verify: bool = False, overlay: str | os.PathLike | None = None):
        self.directory = Path(directory)
        self.manifest = Manifest.load(self.directory)
        if any(s is None for s in self.manifest.shards):
            raise InputFileError(self.directory / "manifest.json", "lists a shard not yet written: an unfinished set")
        self.shards: tuple[ShardEntry, ...] = tuple(s for s in self.manifest.shards if s is not None)
        self._check_listing()
        counts = [s.samples for s in self.shards]
        self._starts = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self._handles: dict[int, h5py.File] = {}
        self._pid = os.getpid()
        self.overlay = RecordSet(overlay) if overlay is not None else None
        if self.overlay is not None:
            base = self.overlay.manifest.base
            if base is None or base.fingerprint != self.manifest.fingerprint:
                raise InputFileError(self.overlay.directory, "overlay was not made from this base record set")
        if verify:
            self.verify()

    def __len__(self) -> int:
        return int(self._starts[-1])

    @property
    def reference_spec(self) -> ReferenceSpec | None:
        """How these records made their reference maps (None for sets with no laser layer)."""
        return self.manifest.reference

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_handles"] = {}
        return state

    def verify(self) -> None:
        """Check the manifest against itself and the files: shards named once each, in order
        (shard-00000.h5, shard-00001.h5, ...), none on disk left out of the list, every listed
        file present with its sha256, each holding as many samples as listed, and the total the
        sum. InputFileError naming the file and the problem."""
        mpath = self.directory / "manifest.json"
        names = {s.file for s in self.shards}
        unlisted = sorted(p.name for p in self.directory.glob("shard-*.h5") if p.name not in names)
        if unlisted:
            raise InputFileError(
                mpath, f"does not list {', '.join(unlisted[:5])}, which lie beside it: a shortened manifest"
            )
        for k in range(len(self.shards)):
            self.verify_shard(k, with_overlay=False)
        if self.overlay is not None:
            self.overlay.verify()

    def verify_shard(self, k: int, with_overlay: bool = True) -> None:
        """Check shard ``k`` (and, ``with_overlay``, the overlay's shard ``k``) against the
        manifest: present, its sha256 as listed, as many samples as listed; InputFileError naming
        the file. Cheap enough to run on every shard a command reads (verify_samples)."""
        s = self.shards[k]
        p = self.directory / s.file
        if not p.exists():
            raise InputFileError(p, "shard listed in the manifest is missing")
        if file_sha256(p) != s.sha256:
            raise InputFileError(p, "sha256 does not match the manifest: the shard is corrupt or was changed")
        rows = self._rows(p)
        if rows != s.samples:
            raise InputFileError(p, f"holds {rows} samples, the manifest says {s.samples}")
        if with_overlay and self.overlay is not None:
            self.overlay.verify_shard(k)

    def verify_samples(self, indices: list[int]) -> list[Path]:
        """Check (verify_shard) every shard that holds one of the samples ``indices``, before any
        is read; returns the shard files checked (the overlay's too)."""
        ks = sorted({self.locate(int(i))[0] for i in indices})
        for k in ks:
            self.verify_shard(k)
        sets = [self] + ([self.overlay] if self.overlay is not None else [])
        return [rs.directory / rs.shards[k].file for rs in sets for k in ks]

    def _check_listing(self) -> None:
        """What a manifest must say of its shards before any is read (cheap: no file opened)."""
        mpath = self.directory / "manifest.json"
        names = [s.file for s in self.shards]
        expected = [f"shard-{k:05d}.h5" for k in range(len(names))]
        if names != expected:
            raise InputFileError(
                mpath,
                f"lists shards {names[:4]}{'...' if len(names) > 4 else ''}; a record set lists "
                f"shard-00000.h5, shard-00001.h5, ... each once, in order",
            )
        for s in self.shards:
            if not (self.directory / s.file).is_file():
                raise InputFileError(self.directory / s.file, "shard listed in the manifest is missing")
        total = sum(s.samples for s in self.shards)
        if self.manifest.samples != total:
            raise InputFileError(mpath, f"says {self.manifest.samples} samples, its shards list {total}")

    @staticmethod
    def _rows(path: Path) -> int:
        """Samples in a shard: the length of its per-sample datasets (0 for an empty shard)."""
        try:
            with h5py.File(path, "r") as f:
                lengths = {f[k].shape[0] for k in f if not f[k].attrs.get("shared", False) and f[k].ndim > 0}
        except OSError as exc:
            raise InputFileError(path, f"not a readable HDF5 shard: {exc}") from None
        if len(lengths) > 1:
            raise InputFileError(path, f"its datasets disagree on the sample count ({sorted(lengths)})")
        return lengths.pop() if lengths else 0

    def _shard(self, k: int) -> h5py.File:
        if self._pid != os.getpid():
            self._handles, self._pid = {}, os.getpid()
        if k not in self._handles:
            p = self.directory / self.shards[k].file
            try:
                self._handles[k] = h5py.File(p, "r")
            except OSError as exc:
                raise InputFileError(p, f"cannot open shard: {exc}") from exc
        return self._handles[k]

    def locate(self, i: int) -> tuple[int, int]:
        if not 0 <= i < len(self):
            raise IndexError(f"sample {i} outside 0..{len(self) - 1}")
        k = int(np.searchsorted(self._starts, i, side="right") - 1)
        return k, i - int(self._starts[k])

    def keys(self) -> list[str]:
        k = next((j for j, s in enumerate(self.shards) if s.samples > 0), 0)
        names = sorted(self._shard(k).keys())
        if self.overlay is not None:
            names = sorted(set(names) | set(self.overlay.keys()))
        return names

    def sample(self, i: int) -> Sample:
        """Sample i, typed (records.schema.Sample, with its resized copies at the set's sizes)."""
        return Sample.from_row(self.row(i), tuple(self.manifest.sizes or ()))

    def row(self, i: int, keys: list[str] | None = None) -> dict[str, np.ndarray | str]:
        """Sample i's stored columns as {name: array (or str)}, the shard's shared ones included;
        keys restricts what is read (the loaders' path: only the columns they use)."""
        k, j = self.locate(i)
        f = self._shard(k)
        over = self.overlay._shard(k) if self.overlay is not None else None
        out: dict = {}
        for name in keys or self.keys():
            split_column_name(name)  # KeyError for a name the schema does not know
            src = over if over is not None and name in over else f
            if name not in src:
                raise KeyError(f"{self.directory}: no dataset {name!r} (has {sorted(src.keys())})")
            ds = src[name]
            if ds.attrs.get("shared", False):
                out[name] = ds[()]
            else:
                if j >= ds.shape[0]:
                    raise InputFileError(
                        Path(src.filename),
                        f"holds {ds.shape[0]} samples, the manifest says more "
                        f"(sample {i} would be its row {j}): run inspect --verify",
                    )
                v = ds[j]
                out[name] = v.decode() if isinstance(v, bytes) else v
        return out

    def close(self) -> None:
        for h in self._handles.values():
            h.close()
        self._handles = {}

"""The manifest of a record set: what made it, and a checksum per shard."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

from ..errors import InputFileError
from .direct_write import MemoryFile, write_new_file_synced
from .schema import SCHEMA_VERSION

__all__ = ["Manifest", "MANIFEST_NAME", "PARTIAL_NAME", "SCHEMA_VERSION", "file_sha256", "fingerprint", "write_json_atomic",
           "write_bytes_atomic"]

MANIFEST_NAME = "manifest.json"
PARTIAL_NAME = "manifest.partial.json"  # progress of an unfinished run: the shards already done


def file_sha256(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()


def fingerprint(obj: Any) -> str:
    """sha256 of a JSON-able object in canonical form (sorted keys, no spaces)."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def write_bytes_atomic(path: str | os.PathLike, data: bytes | MemoryFile) -> None:
    """Write ``data`` to ``path`` through a temporary name unique to this process, synced (large
    files with O_DIRECT where allowed: records.direct_write) and renamed when complete; nothing is
    left behind on failure, and an OSError (a full disk, say) names ``path``."""
    path = Path(path)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")  # unique per process: two writers never share one
    try:
        write_new_file_synced(tmp, data)  # large files past the page cache (records.direct_write)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_json_atomic(path: str | os.PathLike, obj: Any) -> None:
    """Strict JSON (no NaN or infinity), written atomically (write_bytes_atomic)."""
    write_bytes_atomic(path, (json.dumps(obj, indent=2, sort_keys=True, allow_nan=False) + "\n").encode())


class Manifest(dict):
    """A manifest is a plain dict (see DESIGN §5) with helpers to load, save and check it.

    Built by ``records.schema.build_manifest`` (its docstring lists the keys): schema_version,
    kind ("base" | "overlay"), layer, dataset, split, image_size [W, H], sizes (resized copies,
    "WxH"), params (every option that shaped the data), source, fingerprint, columns, reference
    (the ReferenceSpec), laserline_version, shards [{file, samples, sha256, skipped}], samples,
    and for overlays base {fingerprint, path relative to the overlay}.
    """

    @classmethod
    def load(cls, directory: str | os.PathLike, name: str = MANIFEST_NAME) -> "Manifest":
        """Read and check a manifest (also a partial one: it has the same schema)."""
        path = Path(directory) / name
        if not path.exists():
            raise InputFileError(path, "no manifest: not a laserline record set (or an unfinished one)")
        try:
            with open(path) as fh:
                data = json.load(fh)
        except json.JSONDecodeError as exc:
            raise InputFileError(path, f"manifest is not valid JSON: {exc}") from exc
        if not isinstance(data, dict):
            raise InputFileError(path, "manifest is not a JSON object")
        version = data.get("schema_version")
        if version != SCHEMA_VERSION:
            made_by = data.get("laserline_version", "an unknown version")
            raise InputFileError(
                path, f"record schema {version!r} (written by laserline {made_by}); this laserline reads schema "
                      f"{SCHEMA_VERSION} only (see laserline/records/schema.py): prepare the records again")
        return cls(data)

    def save(self, directory: str | os.PathLike, name: str = MANIFEST_NAME) -> None:
        write_json_atomic(Path(directory) / name, dict(self))

    @property
    def hash(self) -> str:
        """sha256 of the whole manifest (the shards' checksums included): names this exact set."""
        return fingerprint(dict(self))

"""The manifest of a record set: what made it, and a checksum per shard."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

from ..errors import InputFileError

__all__ = ["Manifest", "MANIFEST_NAME", "PARTIAL_NAME", "SCHEMA_VERSION", "file_sha256", "fingerprint", "write_json_atomic"]

MANIFEST_NAME = "manifest.json"
PARTIAL_NAME = "manifest.partial.json"  # progress of an unfinished run: the shards already done
SCHEMA_VERSION = 1


def file_sha256(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()


def fingerprint(obj: Any) -> str:
    """sha256 of a JSON-able object in canonical form (sorted keys, no spaces)."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def write_json_atomic(path: str | os.PathLike, obj: Any) -> None:
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as fh:
        json.dump(obj, fh, indent=2, sort_keys=True)
        fh.write("\n")
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


class Manifest(dict):
    """A manifest is a plain dict (see DESIGN §5) with helpers to load, save and check it.

    Keys: schema_version, kind ("base" | "overlay"), dataset, split, image_size [W, H], sizes
    (resized copies, "WxH"), params (every option that shaped the data), source, fingerprint
    (of params + source: what identifies the job), laserline_version, shards [{file, samples,
    sha256, skipped}], samples, and for overlays base {fingerprint, path}.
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
        if not isinstance(data, dict) or data.get("schema_version") != SCHEMA_VERSION:
            raise InputFileError(path, f"unsupported manifest schema {data.get('schema_version')!r}; expected {SCHEMA_VERSION}")
        return cls(data)

    def save(self, directory: str | os.PathLike, name: str = MANIFEST_NAME) -> None:
        write_json_atomic(Path(directory) / name, dict(self))

    @property
    def hash(self) -> str:
        """sha256 of the whole manifest (the shards' checksums included): names this exact set."""
        return fingerprint(dict(self))

"""The identity of a job's input files: the full sha256 of each, so that a resume can tell
whether its inputs are the ones the records already written were made from.

``identify_inputs`` hashes every file of a job (a label each, such as ``mat`` or
``2011_09_26/calib_cam_to_cam.txt``), in threads; ``write_listing`` keeps the result in the
output set as ``inputs.json`` (label -> path, bytes, sha256, and the file's stat when it was
hashed). That listing is also the cache: a later run of the job on the same output set takes
a file's sha256 from it without reading the file again when the file's device, inode, size,
mtime and ctime (nanoseconds) are all as they were, so a resume does not rehash a 2.8 GB .mat.
A rewritten file has a new mtime and ctime (ctime cannot be set back, as ``touch`` sets mtime),
so it is read again; and an entry whose file changed less than ``RACY_S`` before it was hashed
is never trusted (a second write in the same clock tick would leave the stat as it was: git's
"racily clean" rule). Pure file identity: nothing here knows a dataset.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from ..errors import InputFileError
from .manifest import file_sha256, fingerprint, write_json_atomic

__all__ = ["LISTING_NAME", "RACY_S", "InputFiles", "identify_inputs", "write_listing", "read_listing", "changed_inputs"]

LISTING_NAME = "inputs.json"
RACY_S = 2.0  # a stat this close to its hashing is not trusted (coarse file-system clocks: FAT's is 2 s)


def _stat_key(st: os.stat_result) -> list[int]:
    return [st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns]


@dataclass(frozen=True)
class InputFiles:
    """The identities of a job's inputs: label -> {"path", "bytes", "sha256", "stat",
    "hashed_at_ns"}, or {"path", "missing": True} for a file that is not there (a frame the job
    will skip). ``hashed_bytes``: how much this call read to hash (0 where the cache served)."""

    files: dict[str, dict]
    hashed_bytes: int = 0

    def content(self) -> dict[str, dict]:
        """label -> what identifies the content ({bytes, sha256} or {missing}): no path, no stat."""
        return {
            k: ({"missing": True} if v.get("missing") else {"bytes": v["bytes"], "sha256": v["sha256"]})
            for k, v in self.files.items()
        }

    def digest(self) -> str:
        """sha256 of ``content()``: one name for every input's bytes (the job's fingerprint holds it)."""
        return fingerprint(self.content())

    def manifest_field(self) -> dict:
        """What the manifest says of the inputs (the listing beside it says which files)."""
        return {"listing": LISTING_NAME, "files": len(self.files), "sha256": self.digest()}


def read_listing(directory: str | os.PathLike) -> dict[str, dict] | None:
    """The listing in ``directory`` (label -> entry), None where there is none or it is unreadable."""
    try:
        data = json.loads((Path(directory) / LISTING_NAME).read_text())
    except (OSError, ValueError):
        return None
    files = data.get("files") if isinstance(data, dict) else None
    return files if isinstance(files, dict) and all(isinstance(v, dict) for v in files.values()) else None


def _cached(entry: dict | None, key: list[int]) -> str | None:
    """The entry's sha256 if it may be trusted for a file whose stat is ``key``."""
    if not entry or entry.get("missing") or entry.get("stat") != key:
        return None
    changed_ns = max(key[3], key[4])
    if int(entry.get("hashed_at_ns", 0)) - changed_ns < RACY_S * 1e9:
        return None
    sha = entry.get("sha256")
    return sha if isinstance(sha, str) and len(sha) == 64 else None


def _hash_one(path: Path) -> tuple[dict, int]:
    """(entry, bytes read) of one file, hashed whole; InputFileError where it changed while read."""
    try:
        before = os.stat(path)
        sha = file_sha256(path)
        after = os.stat(path)
    except FileNotFoundError:
        return {"path": str(path), "missing": True}, 0
    except OSError as exc:
        raise InputFileError(path, f"cannot read it: {exc.strerror or exc}") from None
    if _stat_key(before) != _stat_key(after):
        raise InputFileError(path, "changed while it was being read; run again when nothing writes it")
    return (
        {
            "path": str(path),
            "bytes": after.st_size,
            "sha256": sha,
            "stat": _stat_key(after),
            "hashed_at_ns": time.time_ns(),
        },
        after.st_size,
    )


def identify_inputs(
    files: Mapping[str, str | os.PathLike], cache_dir: str | os.PathLike | None = None, workers: int | None = None
) -> InputFiles:
    """The identity of every file in ``files`` (label -> path): its full sha256, taken from the
    listing in ``cache_dir`` where that may be trusted (module doc), else read and hashed
    (``workers`` threads; default up to 8). A file that does not exist is recorded as missing."""
    cache = read_listing(cache_dir) if cache_dir is not None else None
    by_inode = {}
    for entry in (cache or {}).values():
        stat = entry.get("stat")
        if isinstance(stat, list) and len(stat) == 5:
            by_inode[(stat[0], stat[1])] = entry
    out: dict[str, dict] = {}
    todo: list[tuple[str, Path]] = []
    for label, p in files.items():
        path = Path(p).resolve()
        try:
            key = _stat_key(os.stat(path))
        except FileNotFoundError:
            out[label] = {"path": str(path), "missing": True}
            continue
        except OSError as exc:
            raise InputFileError(path, f"cannot read it: {exc.strerror or exc}") from None
        entry = by_inode.get((key[0], key[1]))
        sha = _cached(entry, key)
        if sha is not None:
            out[label] = {
                "path": str(path),
                "bytes": key[2],
                "sha256": sha,
                "stat": key,
                "hashed_at_ns": entry["hashed_at_ns"],
            }
        else:
            todo.append((label, path))
    hashed = 0
    if todo:
        n = workers or min(8, os.cpu_count() or 1, len(todo))
        with ThreadPoolExecutor(max_workers=max(1, n)) as pool:  # hashlib lets go of the GIL on large blocks
            for (label, _), (entry, read) in zip(todo, pool.map(lambda t: _hash_one(t[1]), todo)):
                out[label] = entry
                hashed += read
    return InputFiles({label: out[label] for label in files}, hashed)


def write_listing(directory: str | os.PathLike, inputs: InputFiles) -> None:
    """Write ``inputs.json`` (atomically) into the output set ``directory``."""
    write_json_atomic(Path(directory) / LISTING_NAME, {"sha256": inputs.digest(), "files": inputs.files})


def changed_inputs(listing: Mapping[str, dict], inputs: InputFiles) -> list[str]:
    """One line per input whose content differs from the listing's entry under the same label
    (naming the file, then and now); labels in only one of them are not compared here."""
    lines = []
    for label, now in inputs.files.items():
        then = listing.get(label)
        if not isinstance(then, dict):
            continue
        was = "missing" if then.get("missing") else (then.get("bytes"), then.get("sha256"))
        is_ = "missing" if now.get("missing") else (now.get("bytes"), now.get("sha256"))
        if was == is_:
            continue
        where = now["path"] if then.get("path") in (None, now["path"]) else f"{now['path']} (then {then['path']})"
        if was == "missing":
            lines.append(f"{where}: did not exist when the records were begun, and exists now")
        elif is_ == "missing":
            lines.append(f"{where}: existed when the records were begun, and is gone now")
        else:
            lines.append(
                f"{where}: its content changed (sha256 {str(was[1])[:12]}, {was[0]} bytes then; "
                f"{str(is_[1])[:12]}, {is_[0]} bytes now)"
            )
    return lines

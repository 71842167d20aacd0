"""Sharded HDF5 training records with a manifest (plain h5py; no torch).

A record set is a directory: ``manifest.json`` + ``shard-00000.h5``, ``shard-00001.h5``, ...
Each shard stacks its samples along axis 0, one sample per chunk, compressed per column
(hdf5plugin's Blosc lz4 for depth maps, Zstandard level 1 for the rest; deterministic; the
manifest's ``codecs`` lists them): open shards with h5py after ``import hdf5plugin`` (importing
laserline.records does it). A shard is written under a
temporary name and renamed when complete; the manifest is written last.
"""

from .manifest import MANIFEST_NAME, SCHEMA_VERSION, Manifest, file_sha256
from .reader import RecordSet
from .writer import write_shard

__all__ = ["Manifest", "MANIFEST_NAME", "SCHEMA_VERSION", "file_sha256", "RecordSet", "write_shard"]

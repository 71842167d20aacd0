"""A checkpoint's metadata, typed (CheckpointMeta), and the checks of records against it; no torch.

Apart from checkpoint.py (the files, in torch's format) so that a model exported to ONNX
(model/onnx_export.py), which carries the same metadata, is read and checked without torch
(model/onnx_predictor.py). checkpoint.py re-exports every name here.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from ..errors import LaserlineError
from ..geometry.camera import Size
from ..geometry.reference import ReferenceSpec
from ..records import RecordSet
from .config import IMAGENET_MEAN, IMAGENET_STD, NetConfig, TrainConfig

__all__ = [
    "CheckpointMeta",
    "RecordsExpectation",
    "REFERENCE_INPUTS",
    "META_KEYS",
    "LEGACY_REFERENCE_PARAMS",
    "REFERENCE_PARAMS",
    "check_records_match",
    "checkpoint_reference_spec",
    "reference_column",
]

# what a network takes as its reference: the first laser's (column reference) or all lasers'
# in one (column reference_combined, prep-nyu --combine-lasers); the checkpoint says which
REFERENCE_INPUTS = {"laser": "reference", "combined": "reference_combined"}

# the metadata keys of a checkpoint of this laserline, in the order they are written
META_KEYS = (
    "iteration",
    "iterations_planned",
    "net_config",
    "train_config",
    "normalisation",
    "val_records",
    "records",
    "records_manifest_hash",
    "records_expect",
    "reference_spec",
    "reference_input",
    "world_size",
)
LEGACY_REFERENCE_PARAMS = "reference_params"  # checkpoints of laserline before record schema 2
REFERENCE_PARAMS = ("median_window", "min_depth_m", "max_depth_m")


@dataclass(frozen=True)
class RecordsExpectation:
    """What records a checkpoint predicts on must match (check_records_match): the training
    records' dataset and laser height, the resized copies the network takes ("64x48"; None: full
    resolution) and, for a network on combined references, the laser heights combined (metres)."""

    dataset: str | None = None
    laser_height_m: float | None = None
    size: str | None = None
    combined_heights_m: tuple[float, ...] | None = None

    def to_dict(self) -> dict[str, Any]:
        d = {"dataset": self.dataset, "laser_height_m": self.laser_height_m, "size": self.size}
        if self.combined_heights_m is not None:
            d["combined_heights_m"] = list(self.combined_heights_m)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RecordsExpectation:
        heights = d.get("combined_heights_m")
        return cls(
            d.get("dataset"), d.get("laser_height_m"), d.get("size"), None if heights is None else tuple(heights)
        )


@dataclass(frozen=True)
class CheckpointMeta:
    """A checkpoint's metadata, typed. ``iteration``: the iterations trained; ``iterations_planned``:
    the run's total (None in checkpoints before it was kept); ``rgb_mean``/``rgb_std``: the
    ImageNet normalisation of the input image (0..1 scale); ``records``: the training record sets,
    ``records_manifest_hash`` their manifests' hashes; ``reference_spec``: how their references
    were made (None where they say nothing); ``reference_input``: "laser" or "combined"
    (REFERENCE_INPUTS); ``world_size``: the processes it was trained on (torchrun; 1 in
    checkpoints before it was kept); ``stored``: the metadata keys the file holds (a checkpoint of an older
    laserline lacks some; ``to_dict`` writes those alone, so the file's dict comes back as read)."""

    net_config: NetConfig
    train_config: TrainConfig
    iteration: int
    records: tuple[str, ...]
    records_manifest_hash: tuple[str, ...]
    records_expect: RecordsExpectation = RecordsExpectation()
    reference_spec: ReferenceSpec | None = None
    reference_input: str = "laser"
    iterations_planned: int | None = None
    val_records: tuple[str, ...] = ()
    rgb_mean: tuple[float, ...] = tuple(IMAGENET_MEAN.tolist())
    rgb_std: tuple[float, ...] = tuple(IMAGENET_STD.tolist())
    world_size: int = 1
    stored: frozenset[str] = field(default=frozenset(META_KEYS), repr=False)

    def __post_init__(self) -> None:
        if self.reference_input not in REFERENCE_INPUTS:
            raise ValueError(f"reference_input must be one of {sorted(REFERENCE_INPUTS)}, got {self.reference_input!r}")

    @property
    def reference_column(self) -> str:
        """The records' column the network takes as its reference ("reference" or "reference_combined")."""
        return REFERENCE_INPUTS[self.reference_input]

    def input_size(self, image_size: Size) -> Size:
        """The size the network takes: its training records' resized copies, or the image's own."""
        return Size.parse(self.records_expect.size) if self.records_expect.size else image_size

    def to_dict(self) -> dict[str, Any]:
        """The checkpoint file's metadata keys (the keys of ``stored``, in META_KEYS order)."""
        spec = None if self.reference_spec is None else self.reference_spec.to_dict()
        d = {
            "iteration": self.iteration,
            "iterations_planned": self.iterations_planned,
            "net_config": self.net_config.to_dict(),
            "train_config": self.train_config.to_dict(),
            "normalisation": {"mean": list(self.rgb_mean), "std": list(self.rgb_std)},
            "val_records": list(self.val_records),
            "records": list(self.records),
            "records_manifest_hash": list(self.records_manifest_hash),
            "records_expect": self.records_expect.to_dict(),
            "reference_spec": spec,
            "reference_input": self.reference_input,
            "world_size": self.world_size,
        }
        if LEGACY_REFERENCE_PARAMS in self.stored and spec is not None:
            d[LEGACY_REFERENCE_PARAMS] = {k: spec[k] for k in REFERENCE_PARAMS}
        return {k: v for k, v in d.items() if k in self.stored}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> CheckpointMeta:
        """The metadata of a checkpoint's dict (any other keys, the weights', are left alone);
        ValueError naming what is missing or malformed."""
        try:
            spec = d.get("reference_spec")
            if spec is not None:
                spec = ReferenceSpec.from_dict(spec)
            elif d.get(LEGACY_REFERENCE_PARAMS) is not None:
                spec = ReferenceSpec(None, **d[LEGACY_REFERENCE_PARAMS])
            norm = d.get("normalisation") or {}
            return cls(
                NetConfig.from_dict(d["net_config"]),
                TrainConfig.from_dict(d["train_config"]),
                int(d["iteration"]),
                tuple(d["records"]),
                tuple(d["records_manifest_hash"]),
                RecordsExpectation.from_dict(d.get("records_expect") or {}),
                spec,
                d.get("reference_input", "laser"),
                d.get("iterations_planned"),
                tuple(d.get("val_records", ())),
                tuple(norm.get("mean", IMAGENET_MEAN.tolist())),
                tuple(norm.get("std", IMAGENET_STD.tolist())),
                int(d.get("world_size", 1)),
                frozenset(k for k in (*META_KEYS, LEGACY_REFERENCE_PARAMS) if k in d),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"its metadata: {type(exc).__name__}: {exc}") from None


def reference_column(meta: CheckpointMeta) -> str:
    """The records' column a checkpoint's network takes as its reference (older checkpoints: the laser's)."""
    return meta.reference_column


def checkpoint_reference_spec(meta: CheckpointMeta) -> ReferenceSpec:
    """The ReferenceSpec a checkpoint's training records used; LaserlineError for a checkpoint without one."""
    if meta.reference_spec is None:
        raise LaserlineError("the checkpoint does not say how its references were made: train it again")
    return meta.reference_spec


def check_records_match(meta: CheckpointMeta, records: RecordSet, allow_other_laser: bool = False) -> None:
    """Refuse records the checkpoint was not made for, saying what differs."""
    expect = meta.records_expect
    m = records.manifest
    problems = []
    sizes = [str(s) for s in m.sizes or ()]
    if expect.dataset and m.dataset != expect.dataset:
        problems.append(f"dataset {m.dataset!r}, the checkpoint was trained on {expect.dataset!r}")
    if expect.size and str(expect.size) not in sizes:
        problems.append(f"no {expect.size} copies (has {sizes or 'none'}); prepare them with --size {expect.size}")
    if not allow_other_laser and expect.laser_height_m is not None and m.laser_height_m != expect.laser_height_m:
        problems.append(f"laser at {m.laser_height_m} m, the checkpoint's at {expect.laser_height_m} m")
    if expect.combined_heights_m is not None:
        combined = m.reference_combined
        here = combined.get("laser_heights_m") if isinstance(combined, dict) else None
        if here is None:
            problems.append("no combined reference (the checkpoint takes one; prepare with prep-nyu --combine-lasers)")
        elif list(here) != list(expect.combined_heights_m) and not allow_other_laser:
            problems.append(f"lasers combined at {here} m, the checkpoint's at {list(expect.combined_heights_m)} m")
    here = None if m.reference is None else m.reference.to_dict()
    # (a checkpoint before record schema 2 kept only its filter's parameters: nothing to compare)
    if meta.reference_spec is not None and LEGACY_REFERENCE_PARAMS not in meta.stored and here is not None:
        trained = meta.reference_spec.to_dict()
    else:
        trained = None
    if trained is not None and trained != here:
        differ = sorted(k for k in set(trained) | set(here) if trained.get(k) != here.get(k))
        problems.append(f"references made differently ({', '.join(differ)} differ from the training records')")
    if problems:
        raise LaserlineError(f"{records.directory}: does not match the checkpoint: " + "; ".join(problems))

"""laserline.records.manifest: the typed manifest, the same JSON in and out."""

import json

import pytest

from laserline.errors import InputFileError
from laserline.geometry.camera import Size
from laserline.geometry.reference import ReferenceSpec
from laserline.geometry.scan import SENSOR_PRESETS
from laserline.records.manifest import (
    MANIFEST_NAME,
    PER_SHARD_IMAGE_SIZE,
    BaseRef,
    Manifest,
    ShardEntry,
    SkippedFrame,
)
from laserline.records.schema import SCHEMA_VERSION, Layer


def assert_round_trip(directory) -> Manifest:
    """The file's JSON, read into a Manifest and written out again, is the same JSON."""
    data = json.loads((directory / MANIFEST_NAME).read_text())
    m = Manifest.load(directory)
    assert m.to_json() == data
    assert Manifest.from_json(m.to_json()) == m
    return m


def test_base_and_overlay_sets_round_trip(noisy_records):
    base = assert_round_trip(noisy_records)
    assert base.is_base and base.overlays == ("laser-0.40m",) and base.sizes == (Size(64, 48),)
    assert all(isinstance(e, ShardEntry) and e.is_base for e in base.shards)
    over = assert_round_trip(noisy_records / "laser-0.40m")
    assert not over.is_base and over.base == BaseRef(base.fingerprint, "..") and over.laser_height_m == 0.4
    assert all(e.empty_scans is not None and not e.is_base for e in over.shards)


def test_build_a_base_and_an_overlay_manifest():
    shards = [
        ShardEntry(
            "shard-00000.h5",
            3,
            "a",
            (SkippedFrame("7", "no_floor", "no floor"),),
            (),
            (),
            (16, 12),
            ("s",),
            ("depth", "rgb"),
        ),
        None,
    ]
    spec = ReferenceSpec(SENSOR_PRESETS["hokuyo-utm30lx"], seed=3)
    m = Manifest.build(
        Layer.BASE,
        {"dataset": "nyu-labeled", "sizes": ["16x12"], "image_size": [16, 12]},
        "fp",
        shards,
        ["rgb", "depth"],
        spec,
    )
    assert m.schema_version == SCHEMA_VERSION and m.kind == "base" and m.samples == 3 and m.reference == spec
    assert m.sizes == (Size(16, 12),) and m.image_size == (16, 12) and [s.frame_id for s in m.skipped] == ["7"]
    assert Manifest.from_json(json.loads(json.dumps(m.to_json()))) == m
    o = Manifest.build(Layer.LASER, {}, "fp2", shards[:1], ["reference"], spec, base=BaseRef("fp", ".."))
    assert o.kind == "overlay" and o.to_json()["base"] == {"fingerprint": "fp", "path": ".."}
    with pytest.raises(ValueError, match="names its base"):
        Manifest.build(Layer.SWEEP, {}, "x", [], [])
    with pytest.raises(TypeError):
        Manifest.build(Layer.BASE, {"datset": "typo"}, "fp", [], [])  # a field the manifest does not have


def test_per_shard_image_size_and_unknown_keys_survive_the_round_trip():
    m = Manifest.build(Layer.BASE, {"image_size": PER_SHARD_IMAGE_SIZE, "params": {}}, "fp", [], [])
    assert m.image_size is None and m.image_size_per_shard
    d = {**m.to_json(), "written_by_a_newer_tool": {"x": 1}}
    assert d["image_size"] == PER_SHARD_IMAGE_SIZE and Manifest.from_json(d).to_json() == d


def test_non_finite_values_are_refused():
    with pytest.raises(ValueError, match="params.h"):
        Manifest.build(Layer.BASE, {"params": {"h": float("inf")}}, "fp", [], [])


@pytest.mark.parametrize(
    "change, problem",
    [
        (lambda d: d.pop("shards"), "has no 'shards'"),
        (lambda d: d.update(samples=-1), "'samples' is -1, not a count"),
        (lambda d: d["shards"][0].update(sha256=5), "'sha256' is 5, not a string"),
        (lambda d: d.update(image_size="big"), "'image_size' is 'big'"),
    ],
)
def test_a_manifest_not_in_the_format_is_refused_naming_the_file(noisy_records, tmp_path, change, problem):
    d = json.loads((noisy_records / MANIFEST_NAME).read_text())
    change(d)
    (tmp_path / MANIFEST_NAME).write_text(json.dumps(d))
    with pytest.raises(InputFileError, match=problem) as info:
        Manifest.load(tmp_path)
    assert str(tmp_path / MANIFEST_NAME) in str(info.value)

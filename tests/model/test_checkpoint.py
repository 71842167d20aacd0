"""model.checkpoint: typed metadata that reads and writes the file's own dict, old checkpoints,
whole-checkpoint hashes and finiteness (issue 18, item 2), atomic writes (item 9).

The corrupt-checkpoint tests run the real CLI in a subprocess: a refusal is one line, no traceback."""

from __future__ import annotations

import shutil
from dataclasses import replace

import pytest

torch = pytest.importorskip("torch", reason="torch is the [train] extra: pip install -e '.[train]'")

from laserline.errors import LaserlineError  # noqa: E402
from laserline.geometry.reference import ReferenceSpec  # noqa: E402
from laserline.model.checkpoint import (  # noqa: E402
    META_KEYS,
    CheckpointMeta,
    RecordsExpectation,
    check_records_match,
    checkpoint_reference_spec,
    checkpoint_sha256,
    load_checkpoint,
    read_checkpoint,
    weights_sha256,
)
from laserline.model.data import RecordsDataset  # noqa: E402
from laserline.model.train import CONFIGS, train  # noqa: E402
from laserline.records import RecordSet  # noqa: E402
from tests.subprocess_cli import cli, one_error_line  # noqa: E402


@pytest.fixture(scope="module")
def small_records(tiny_records):
    """4 synthetic frames with 64x48 copies (the faults' records were the same frames, in 2 shards)."""
    return tiny_records


@pytest.fixture(scope="module")
def checkpoint(small_records, tmp_path_factory):
    """A run of 2 iterations of the tiny config: its folder holds checkpoint.pt."""
    return train([str(small_records)], tmp_path_factory.mktemp("ck") / "m", CONFIGS["tiny"], iters=2, progress=False)


def _old_style(ck: dict) -> dict:
    """The checkpoint as laserline before issue 18 and record schema 2 wrote it: no iterations_planned,
    val_records, reference_input or whole-checkpoint hash; the reference's filter parameters alone."""
    old = {
        k: v
        for k, v in ck.items()
        if k not in ("iterations_planned", "val_records", "reference_input", "reference_spec", "checkpoint_sha256")
    }
    old["reference_params"] = {k: ck["reference_spec"][k] for k in ("median_window", "min_depth_m", "max_depth_m")}
    return old


# -- CheckpointMeta ----------------------------------------------------------------------------------


def test_meta_reads_and_writes_the_files_own_dict(checkpoint, small_records):
    ck = torch.load(checkpoint, weights_only=False)
    meta = CheckpointMeta.from_dict(ck)
    assert meta.to_dict() == {k: ck[k] for k in META_KEYS}
    # types too (a tuple is not a list to the hash): the stored hash vouches for the dict rebuilt
    assert checkpoint_sha256({**ck, **meta.to_dict()}) == ck["checkpoint_sha256"]
    assert meta.iteration == 2 and meta.iterations_planned == 2 and meta.val_records == ()
    assert meta.records == (str(small_records),)
    assert meta.records_manifest_hash == (RecordSet(small_records).manifest.hash,)
    assert meta.records_expect == RecordsExpectation("nyu-labeled", 0.8, "64x48", None)
    assert meta.reference_spec == RecordSet(small_records).reference_spec and meta.reference_input == "laser"
    assert meta.train_config == CONFIGS["tiny"] and meta.net_config == replace(
        CONFIGS["tiny"].net, bin_min=meta.net_config.bin_min, bin_max=meta.net_config.bin_max
    )
    assert meta.reference_column == "reference"
    assert CheckpointMeta.from_dict(meta.to_dict() | {"model": {}}) == meta


def test_an_old_checkpoint_loads_predicts_and_reads_back_as_written(checkpoint, small_records, tmp_path):
    ck = torch.load(checkpoint, weights_only=False)
    old = _old_style(ck)
    torch.save(old, tmp_path / "old.pt")
    net, meta = load_checkpoint(tmp_path / "old.pt")
    assert meta.iterations_planned is None and meta.val_records == () and meta.reference_input == "laser"
    assert "reference_spec" not in meta.stored and "reference_params" in meta.stored
    rebuilt = meta.to_dict()
    assert rebuilt == {k: v for k, v in old.items() if k not in ("model", "model_sha256", "optimizer")}
    spec = checkpoint_reference_spec(meta)
    assert spec == ReferenceSpec(None, **old["reference_params"])
    check_records_match(meta, RecordSet(small_records))  # its filter parameters are not compared with the records'
    with pytest.raises(LaserlineError, match="hashed only the weights"):
        read_checkpoint(tmp_path / "old.pt", need_full_hash=True)
    a, _ = load_checkpoint(checkpoint)
    item = RecordsDataset([small_records], "64x48")[0]
    with torch.no_grad():
        x, ref = item["rgb"][None], item["reference"][None]
        assert torch.equal(net(x, ref), a(x, ref))


def test_a_checkpoint_without_a_reference_spec_says_train_again(checkpoint, tmp_path):
    ck = torch.load(checkpoint, weights_only=False)
    ck["reference_spec"] = None
    meta = CheckpointMeta.from_dict(ck)
    assert meta.reference_spec is None and meta.to_dict()["reference_spec"] is None
    with pytest.raises(LaserlineError, match="train it again"):
        checkpoint_reference_spec(meta)


def test_a_foreign_net_config_is_one_line(checkpoint, small_records, tmp_path):
    ck = torch.load(checkpoint, weights_only=False)
    ck["net_config"]["attention"] = True  # a field this laserline does not know
    ck["checkpoint_sha256"] = checkpoint_sha256(ck)
    torch.save(ck, tmp_path / "foreign.pt")
    with pytest.raises(LaserlineError, match="foreign.pt: not a laserline checkpoint"):
        load_checkpoint(tmp_path / "foreign.pt")
    line = one_error_line(cli("evaluate", "--checkpoint", tmp_path / "foreign.pt", "--records", small_records))
    assert "foreign.pt: not a laserline checkpoint" in line and "attention" in line


def test_records_expectation_of_a_combined_network():
    e = RecordsExpectation("nyu_depth_v2_labeled", 0.8, "64x48", (0.8, 0.4))
    assert e.to_dict() == {
        "dataset": "nyu_depth_v2_labeled",
        "laser_height_m": 0.8,
        "size": "64x48",
        "combined_heights_m": [0.8, 0.4],
    }
    assert RecordsExpectation.from_dict(e.to_dict()) == e
    assert "combined_heights_m" not in RecordsExpectation().to_dict()


# -- files (moved from tests/model/test_train.py) -----------------------------------------------------


def test_checkpoint_round_trip_gives_the_same_predictions(tiny_records, tmp_path):
    ck = train([str(tiny_records)], tmp_path, CONFIGS["tiny"], iters=3, progress=False)
    a, _ = load_checkpoint(ck)
    b, _ = load_checkpoint(ck)
    item = RecordsDataset([tiny_records], "64x48")[0]
    with torch.no_grad():
        la = a(item["rgb"][None], item["reference"][None])
        lb = b(item["rgb"][None], item["reference"][None])
    assert torch.equal(la, lb)


def test_weights_sha256_is_the_stored_one(checkpoint):
    ck = torch.load(checkpoint, weights_only=False)
    assert weights_sha256(ck["model"]) == ck["model_sha256"]
    assert read_checkpoint(checkpoint).model.keys() == ck["model"].keys()


# -- corrupt checkpoints (moved from tests/faults/test_faults.py) ---------------------------------------


def test_a_flipped_bit_in_a_checkpoint_is_refused(checkpoint, small_records, tmp_path):
    ck = torch.load(checkpoint, weights_only=False)
    w = ck["model"]["encoder.conv1.weight"]
    bits = w.view(torch.int32)
    bits.view(-1)[0] ^= 1 << 30  # an exponent bit: a weight of ~1e36
    bad = tmp_path / "bad.pt"
    torch.save(ck, bad)
    line = one_error_line(cli("evaluate", "--checkpoint", bad, "--records", small_records))
    assert "bad.pt: corrupt checkpoint" in line


def _flip_bit(t, bit: int = 30) -> None:
    """Flip one bit of a float32 tensor's first value, in place (bit 30: an exponent bit)."""
    t.view(torch.int32).view(-1)[0] ^= 1 << bit


def _rehash(ck: dict) -> dict:
    """The checkpoint's hashes made to match its (changed) contents, as a run that wrote them would."""
    ck["model_sha256"] = weights_sha256(ck["model"])
    ck["checkpoint_sha256"] = checkpoint_sha256(ck)
    return ck


def test_a_flipped_bit_in_the_optimizer_state_is_refused_on_resume(checkpoint, small_records, tmp_path):
    """Item 2: every tensor of a checkpoint is hashed, not only the weights."""
    ck = torch.load(checkpoint, weights_only=False)
    _flip_bit(ck["optimizer"]["state"][0]["exp_avg_sq"])
    bad = tmp_path / "bad.pt"
    torch.save(ck, bad)
    r = cli("train", "--records", small_records, "--iters", "4", "--out", tmp_path / "m", "--resume", bad)
    line = one_error_line(r)
    assert "bad.pt: corrupt checkpoint" in line
    assert not (tmp_path / "m").exists()


def test_a_run_that_diverges_writes_no_checkpoint(checkpoint, small_records, tmp_path):
    """Item 2: a resumed run whose optimizer state sends the weights to infinity stops in one
    line; the checkpoint it resumed from is left as it was, no later one is written."""
    run = tmp_path / "m"
    shutil.copytree(checkpoint.parent, run)
    ck = torch.load(run / "checkpoint.pt", weights_only=False)
    ck["optimizer"]["state"][0]["exp_avg"].fill_(1e30)  # finite, and hashed as written: a run gone wrong
    torch.save(_rehash(ck), run / "checkpoint.pt")
    before = (run / "checkpoint.pt").read_bytes()
    r = cli("train", "--records", small_records, "--iters", "6", "--out", run, "--resume", run / "checkpoint.pt")
    assert "training diverged" in one_error_line(r)
    assert (run / "checkpoint.pt").read_bytes() == before and not (run / "best.pt").exists()
    assert not list(run.glob("*.tmp"))


def test_non_finite_batchnorm_statistics_in_a_checkpoint_are_refused(checkpoint, small_records, tmp_path):
    """Item 2: a checkpoint whose hash vouches for inf BatchNorm variances is still refused."""
    ck = torch.load(checkpoint, weights_only=False)
    name = next(k for k in ck["model"] if k.endswith("running_var"))
    ck["model"][name][0] = float("inf")
    bad = tmp_path / "inf.pt"
    torch.save(_rehash(ck), bad)
    line = one_error_line(cli("predict", "--checkpoint", bad, "--records", small_records, "--out", tmp_path / "p"))
    assert "inf.pt: corrupt checkpoint" in line and name in line and "infinity" in line
    assert not (tmp_path / "p").exists()


def test_a_killed_checkpoint_write_leaves_no_temporary_behind(checkpoint, small_records, tmp_path):
    """Item 9: the next run on the folder removes what a killed checkpoint write left."""
    run = tmp_path / "m"
    shutil.copytree(checkpoint.parent, run)
    stale = run / "checkpoint.pt.4242.tmp"  # torch.save killed half-way: its temporary
    stale.write_bytes((run / "checkpoint.pt").read_bytes()[:5000])
    cli(
        "train", "--records", small_records, "--iters", "4", "--out", run, "--resume", run / "checkpoint.pt", check_rc=0
    )
    assert not stale.exists() and not list(run.glob("*.tmp"))

import json

import pytest

torch = pytest.importorskip("torch", reason="torch is the [train] extra: pip install -e '.[train]'")

from laserline.model.data import RecordsDataset  # noqa: E402
from laserline.model.train import CONFIGS, load_checkpoint, train  # noqa: E402


@pytest.fixture(scope="module")
def tiny_records(synth_set, tmp_path_factory):
    from laserline.prep.nyu import NyuPrepOptions, prep_nyu

    out = tmp_path_factory.mktemp("tiny") / "r"
    prep_nyu(synth_set / "nyu_depth_v2_labeled.mat", out, NyuPrepOptions(sizes=((64, 48),), frames=(1, 2, 3, 4)), progress=False)
    return out


def test_tiny_config_overfits_a_handful_of_samples(tiny_records, tmp_path):
    ck = train([str(tiny_records)], tmp_path, CONFIGS["tiny"], iters=300, progress=False, log_every=10)
    rows = [json.loads(line) for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    first, last = rows[0]["loss"], min(r["loss"] for r in rows[-5:])
    assert first / last >= 10, (first, last)
    net, meta = load_checkpoint(ck)
    assert meta["iteration"] == 300 and meta["records_manifest_hash"]


def test_checkpoint_round_trip_gives_the_same_predictions(tiny_records, tmp_path):
    ck = train([str(tiny_records)], tmp_path, CONFIGS["tiny"], iters=3, progress=False)
    a, _ = load_checkpoint(ck)
    b, _ = load_checkpoint(ck)
    item = RecordsDataset([tiny_records], "64x48")[0]
    with torch.no_grad():
        la = a(item["rgb"][None], item["reference"][None])
        lb = b(item["rgb"][None], item["reference"][None])
    assert torch.equal(la, lb)
    resumed = train([str(tiny_records)], tmp_path / "more", CONFIGS["tiny"], iters=5, resume=ck, progress=False)
    assert load_checkpoint(resumed)[1]["iteration"] == 5

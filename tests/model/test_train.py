import json

import numpy as np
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


def test_evaluate_scores_and_refuses_mismatched_records(tiny_records, synth_set, tmp_path):
    from click.testing import CliRunner

    from laserline.cli import main
    from laserline.prep.nyu import NyuPrepOptions, prep_nyu

    ck = train([str(tiny_records)], tmp_path / "m", CONFIGS["tiny"], iters=3, progress=False)
    r = CliRunner().invoke(main, ["evaluate", "--checkpoint", str(ck), "--records", str(tiny_records), "--json", str(tmp_path / "m.json")])
    assert r.exit_code == 0, r.output
    assert "crop eigen_nyu, depth 0.001-10 m" in r.output and "delta1" in r.output
    result = json.loads((tmp_path / "m.json").read_text())
    from laserline.records import RecordSet

    assert 0 <= result["delta1"] <= 1 and result["rms"] > 0 and result["images"] == len(RecordSet(tiny_records))
    other = tmp_path / "other"
    prep_nyu(synth_set / "nyu_depth_v2_labeled.mat", other, NyuPrepOptions(heights_m=(1.2,), frames=(1,)), progress=False)
    r = CliRunner().invoke(main, ["evaluate", "--checkpoint", str(ck), "--records", str(other)])
    assert r.exit_code == 2
    assert "does not match the checkpoint" in r.output and "no 64x48 copies" in r.output and "laser at 1.2 m" in r.output


def test_median_refinement_removes_a_spike():
    from laserline.model.evaluate import median_refine

    d = torch.ones(1, 1, 7, 7)
    d[0, 0, 3, 3] = 50.0
    assert median_refine(d)[0, 0, 3, 3].item() == 1.0


def test_predict_writes_millimetre_pngs(tiny_records, tmp_path):
    import cv2
    from click.testing import CliRunner

    from laserline.cli import main

    ck = train([str(tiny_records)], tmp_path / "m", CONFIGS["tiny"], iters=2, progress=False)
    r = CliRunner().invoke(main, ["predict", "--checkpoint", str(ck), "--records", str(tiny_records), "--out", str(tmp_path / "p"), "--limit", "1"])
    assert r.exit_code == 0, r.output
    png = sorted((tmp_path / "p").glob("*[0-9].png"))[0]
    d = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
    assert d.dtype == np.uint16 and d.shape == (480, 640) and 100 < np.median(d) < 10000


def test_sweep_bands_and_plot(tiny_records, tmp_path):
    from click.testing import CliRunner

    from laserline.cli import main
    from laserline.evaluation.sweep import read_sweep

    r = CliRunner().invoke(main, ["sweep", "--records", str(tiny_records), "--out", str(tmp_path / "s"), "--heights", "0.1:2.1:0.5"])
    assert r.exit_code == 0, r.output
    rs, spec = read_sweep(tmp_path / "s")
    assert spec["heights_m"] == [0.1, 0.6, 1.1, 1.6, 2.1]
    h = rs.sample(0)["height_above_floor_m"]
    assert np.nanmin(h) > -0.3 and np.nanmax(h) < 3.5  # a room: floor to ceiling
    ck = train([str(tiny_records)], tmp_path / "m", CONFIGS["tiny"], iters=2, progress=False)
    r = CliRunner().invoke(main, ["evaluate", "--checkpoint", str(ck), "--sweep", str(tmp_path / "s")])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "s" / "sweep.png").exists()
    rows = (tmp_path / "s" / "sweep.csv").read_text().splitlines()
    assert rows[0].startswith("model,height_m,pixels,rms") and len(rows) == 6

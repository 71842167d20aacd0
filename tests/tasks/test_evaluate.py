"""tasks.evaluate: a checkpoint scored on records (and refused mismatched ones), and on a sweep set
(band and mounted sets)."""

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="torch is the [train] extra: pip install -e '.[train]'")

from laserline.model.train import CONFIGS, train  # noqa: E402


def test_sweep_bands_and_plot(tiny_records, tmp_path):
    from click.testing import CliRunner
    from laserline.cli import main

    from laserline.tasks.sweep import read_sweep

    r = CliRunner().invoke(
        main, ["sweep", "--records", str(tiny_records), "--out", str(tmp_path / "s"), "--heights", "0.1:2.1:0.5"]
    )
    assert r.exit_code == 0, r.output
    rs, spec = read_sweep(tmp_path / "s")
    assert spec.heights_m == (0.1, 0.6, 1.1, 1.6, 2.1)
    h = rs.row(0)["height_above_floor_m"]
    assert np.nanmin(h) > -0.3 and np.nanmax(h) < 3.5  # a room: floor to ceiling
    ck = train([str(tiny_records)], tmp_path / "m", CONFIGS["tiny"], iters=2, progress=False)
    r = CliRunner().invoke(main, ["evaluate", "--checkpoint", str(ck), "--sweep", str(tmp_path / "s")])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "s" / "sweep.png").exists()
    rows = (tmp_path / "s" / "sweep.csv").read_text().splitlines()
    assert rows[0].startswith("model,set,height_m,pixels,rms") and len(rows) == 6


def test_evaluate_on_a_mounted_sweep(noisy_records, tmp_path):
    from click.testing import CliRunner
    from laserline.cli import main

    r = CliRunner().invoke(
        main,
        [
            "sweep",
            "--records",
            str(noisy_records),
            "--out",
            str(tmp_path / "s"),
            "--heights",
            "0.4,0.8,3.5",
            "--mount-laser",
        ],
    )
    assert r.exit_code == 0, r.output
    ck = train([str(noisy_records)], tmp_path / "m", CONFIGS["tiny"], iters=2, progress=False)
    r = CliRunner().invoke(main, ["evaluate", "--checkpoint", str(ck), "--sweep", str(tmp_path / "s")])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "s" / "sweep_mounted.png").exists()
    rows = [line.split(",") for line in (tmp_path / "s" / "sweep.csv").read_text().splitlines()[1:]]
    mounted = [row for row in rows if row[1] == "mounted"]
    assert [row[2] for row in mounted] == ["0.4", "0.8", "3.5"] and mounted[2][3] == "0" and mounted[2][4] == "nan"
    band = {row[2]: row for row in rows if row[1] == "band"}
    assert int(band["0.8"][3]) > 0 and np.isfinite(float(band["0.8"][4]))


def test_evaluate_scores_and_refuses_mismatched_records(tiny_records, synth_set, tmp_path):
    from click.testing import CliRunner
    from laserline.cli import main

    from laserline.sources.nyu.prep import NyuPrepOptions, prep_nyu

    ck = train([str(tiny_records)], tmp_path / "m", CONFIGS["tiny"], iters=3, progress=False)
    r = CliRunner().invoke(
        main, ["evaluate", "--checkpoint", str(ck), "--records", str(tiny_records), "--json", str(tmp_path / "m.json")]
    )
    assert r.exit_code == 0, r.output
    assert "crop eigen_nyu, depth 0.001-10 m" in r.output and "delta1" in r.output
    result = json.loads((tmp_path / "m.json").read_text())
    from laserline.records import RecordSet

    assert 0 <= result["delta1"] <= 1 and result["rms"] > 0 and result["images"] == len(RecordSet(tiny_records))
    other = tmp_path / "other"
    prep_nyu(
        synth_set / "nyu_depth_v2_labeled.mat", other, NyuPrepOptions(heights_m=(1.2,), frames=(1,)), progress=False
    )
    r = CliRunner().invoke(main, ["evaluate", "--checkpoint", str(ck), "--records", str(other)])
    assert r.exit_code == 2
    assert "does not match the checkpoint" in r.output and "no 64x48 copies" in r.output
    assert "laser at 1.2 m" in r.output

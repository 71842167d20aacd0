"""laserline.evaluation.sweep: scores per height band and per mounted laser."""

import numpy as np
import pytest

from laserline.evaluation.metrics import NYU_PROTOCOL
from laserline.evaluation.sweep import SweepScores


class TestSweepScores:
    def test_band_and_mounted_rows(self):
        gt = np.full((480, 640), 2.0)
        hmap = np.tile(np.linspace(0.0, 2.0, 480)[:, None], (1, 640))
        scores = SweepScores([0.5, 1.5], 0.05, NYU_PROTOCOL)
        pred = gt.copy()
        pred[hmap > 1.0] = 2.5  # wrong above 1 m
        scores.add_band(pred, gt, hmap)
        scores.add_mounted(0, gt, gt)
        rows = {(r["set"], r["height_m"]): r for r in scores.rows("m")}
        assert rows["band", 0.5]["rms"] == pytest.approx(0.0) and rows["band", 1.5]["rms"] == pytest.approx(0.5)
        assert rows["band", 0.5]["pixels"] > 0 and rows["mounted", 0.5]["rms"] == pytest.approx(0.0)
        assert np.isnan(rows["mounted", 1.5]["rms"]) and rows["mounted", 1.5]["pixels"] == 0

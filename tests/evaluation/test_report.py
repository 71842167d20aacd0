"""evaluation.report: the text ``laserline evaluate`` prints."""

from laserline.evaluation.metrics import KITTI_METRIC_NAMES, METRIC_NAMES
from laserline.evaluation.report import format_kitti_table, format_report, format_table


def _paper(v: float) -> dict:
    return {n: v for n in METRIC_NAMES}


def test_table_one_row_per_model():
    lines = format_table({"rgb": _paper(0.5), "rgb+ref": _paper(0.25)}).splitlines()
    assert lines[0].startswith("model") and all(n in lines[0] for n in METRIC_NAMES)
    assert set(lines[1]) == {"-"} and len(lines[1]) == len(lines[0])
    assert lines[2].startswith("rgb ") and lines[2].count("0.500") == len(METRIC_NAMES)
    assert lines[3].startswith("rgb+ref") and lines[3].count("0.250") == len(METRIC_NAMES)


def test_report_names_sets_frames_and_skipped():
    kitti = {
        "images": 1,
        "pixels": 100,
        "per_image_mean": {n: 1.0 for n in KITTI_METRIC_NAMES},
        "pooled": {n: 2.0 for n in KITTI_METRIC_NAMES},
    }
    assert "mean of 1 image(s)" in format_kitti_table(kitti) and "pooled 100 px" in format_kitti_table(kitti)
    r = {
        "images": 1,
        "protocol": "crop eigen_nyu",
        "refine": True,
        "frames": {
            "requested": 2,
            "samples": 1,
            "scored": 1,
            "gt": "benchmark",
            "skipped": [{"frame_id": "a/7", "reason": "no_benchmark_gt", "problem": "none"}],
        },
        "sets": {"all": {"paper": _paper(0.1), "kitti": kitti, "pixels": 100}},
    }
    text = format_report("m", r)
    assert text.startswith("1 images scored; crop eigen_nyu; refinement on")
    assert "frames: 2 requested, 1 in the records, 1 scored; ground truth: benchmark" in text
    assert "  a/7: no_benchmark_gt" in text and "== all ground-truth pixels: 100 px ==" in text

"""What ``laserline evaluate`` prints: the paper's Table I layout, KITTI's benchmark table and a
checkpoint's report on one record set (text from tasks.evaluate.evaluate_checkpoint's result)."""

from __future__ import annotations

from .metrics import KITTI_METRIC_NAMES, KITTI_METRIC_UNITS, METRIC_NAMES

__all__ = ["format_table", "format_kitti_table", "format_report", "SET_NAMES"]

SET_NAMES = {"all": "all ground-truth pixels", "without_input": "without the input laser's own pixels"}


def format_table(rows: dict[str, dict]) -> str:
    """The paper's Table I layout: one row per model."""
    head = f"{'model':<28}" + "".join(f"{n:>9}" for n in METRIC_NAMES)
    lines = [head, "-" * len(head)]
    for name, r in rows.items():
        lines.append(f"{name:<28}" + "".join(f"{r[n]:>9.3f}" for n in METRIC_NAMES))
    return "\n".join(lines)


def format_kitti_table(kitti: dict) -> str:
    """KITTI's benchmark metrics in its units: the devkit's per-image mean, and pixel-pooled."""
    head = f"{'KITTI benchmark metrics':<28}" + "".join(f"{n:>11}" for n in KITTI_METRIC_NAMES)
    units = f"{'':<28}" + "".join(f"{'(' + KITTI_METRIC_UNITS[n] + ')':>11}" for n in KITTI_METRIC_NAMES)
    lines = [head, units, "-" * len(head)]
    for label, key in (
        (f"mean of {kitti['images']} image(s)", "per_image_mean"),
        (f"pooled {kitti['pixels']} px", "pooled"),
    ):
        lines.append(f"{label:<28}" + "".join(f"{kitti[key][n]:>11.3f}" for n in KITTI_METRIC_NAMES))
    return "\n".join(lines)


def format_report(name: str, r: dict) -> str:
    """What ``laserline evaluate`` prints for one checkpoint on one record set."""
    f = r["frames"]
    lines = [f"{r['images']} images scored; {r['protocol']}; refinement {'on' if r['refine'] else 'off'}"]
    lines.append(
        f"frames: {f['requested']} requested, {f['samples']} in the records, {f['scored']} scored"
        + (f"; ground truth: {f['gt']}" if f.get("gt") else "")
    )
    if f["skipped"]:
        no_gt = [s for s in f["skipped"] if s["reason"] in ("no_benchmark_gt", "bad_benchmark_gt")]
        if no_gt:
            lines.append(f"{len(no_gt)} frame(s) without usable annotated ground truth, not scored:")
            lines += [f"  {s['frame_id']}: {s['reason']}" for s in no_gt]
        other = [s for s in f["skipped"] if s not in no_gt]
        if other:
            lines.append(f"{len(other)} other frame(s) left out by prep:")
            lines += [f"  {s['frame_id']}: {s['reason']}: {s['problem']}" for s in other[:20]]
            if len(other) > 20:
                lines.append(f"  ... and {len(other) - 20} more (see the records' manifest.json)")
    if "input_pixels" in r:
        lines.append(
            f"input laser's own pixels ({r['input_pixels']['rule']}): {r['input_pixels']['pixels']} of the "
            f"scored pixels"
        )
    for k, s in r["sets"].items():
        lines += [
            "",
            f"== {SET_NAMES[k]}: {s['pixels']} px ==",
            format_table({name: s["paper"]}),
            format_kitti_table(s["kitti"]),
        ]
    return "\n".join(lines)

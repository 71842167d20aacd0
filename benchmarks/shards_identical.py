"""The same inputs give the same shard bytes in 1 process, 2 processes and on a Dask cluster.

    python benchmarks/shards_identical.py [--frames 24]

Prepares synthetic NYU frames and KITTI street frames three times each (workers=1, workers=2,
executor="dask" with 2 workers), shards of 8, and compares every shard's sha256 and the manifests.
Prints the codecs the manifest states and the bytes per sample.
"""

from __future__ import annotations

import argparse
import logging
import tempfile
from pathlib import Path

from laserline.records import Manifest, file_sha256
from laserline.sources.kitti.prep import KittiPrepOptions, kitti_frames, prep_kitti
from laserline.sources.nyu.prep import NyuPrepOptions, prep_nyu
from laserline.synth.nyu import synth_nyu
from laserline.synth.streets import synth_kitti


def digest(directory: Path) -> dict[str, str]:
    return {p.relative_to(directory).as_posix(): file_sha256(p) for p in sorted(directory.rglob("*.h5"))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=24)
    args = ap.parse_args()
    logging.getLogger("distributed").setLevel(logging.WARNING)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        synth_nyu(tmp / "nyu", frames=args.frames, seed=1)
        synth_kitti(tmp / "kitti", frames=args.frames, seed=1)
        mat = tmp / "nyu" / "nyu_depth_v2_labeled.mat"
        frames = kitti_frames(tmp / "kitti", date="2011_09_26", drive="1")
        runs = {
            "nyu": lambda out, **kw: prep_nyu(
                mat, out, NyuPrepOptions(shard_size=8, heights_m=(0.8, 0.4)), progress=False, **kw
            ),
            "kitti": lambda out, **kw: prep_kitti(
                tmp / "kitti", out, frames, KittiPrepOptions(shard_size=8), progress=False, **kw
            ),
        }
        for name, run in runs.items():
            sets = {}
            for label, kw in (
                ("1 worker", dict(workers=1)),
                ("2 workers", dict(workers=2)),
                ("dask, 2 workers", dict(workers=2, executor="dask")),
            ):
                out = tmp / f"{name}-{label.replace(' ', '').replace(',', '')}"
                s = run(out, **kw)
                sets[label] = (digest(out), (out / "manifest.json").read_text(), s.samples_written, out)
            ref = sets["1 worker"]
            same = all(v[0] == ref[0] and v[1] == ref[1] for v in sets.values())
            m = Manifest.load(ref[3])
            size = sum(p.stat().st_size for p in ref[3].rglob("*.h5")) / ref[2]
            print(
                f"{name}: {ref[2]} samples, {len(ref[0])} shard files (overlays included); identical bytes and "
                f"manifests across {', '.join(sets)}: {same}; {size / 1e6:.3f} MB per sample"
            )
            print(f"  codecs: {dict(m.codecs)}")


if __name__ == "__main__":
    main()

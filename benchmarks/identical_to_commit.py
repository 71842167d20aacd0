"""Today's tree writes the same shard bytes as an older commit: prep on the same inputs with both.

    python benchmarks/identical_to_commit.py --commit 421e004 [--frames 12]

Checks out ``--commit`` into a temporary git worktree. Then, in a fresh Python process for each
tree, it prepares the same inputs:
- synthetic NYU labeled frames with lasers at 0.80 and 0.40 m (base set and overlay);
- synthetic KITTI street frames;
- synthetic NYU raw scenes;
- the real KITTI fixture drive under ../shared, where that folder is present.

It compares every shard's sha256. It prints the CPU time each tree took, which is only indicative:
it includes the Python start-up and uses one run.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

# Run inside each tree (its own laserline on sys.path first); prints {shard path: sha256} as JSON.
CHILD = r"""
import hashlib, json, sys, time
from pathlib import Path
root, data, out, frames = Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3]), int(sys.argv[4])
sys.path.insert(0, str(root))
import laserline
assert Path(laserline.__file__).resolve().is_relative_to(root.resolve()), laserline.__file__
from laserline.datasets.synthetic import synth_nyu
from laserline.datasets.synthetic_raw import synth_nyu_raw
from laserline.datasets.synthetic_streets import synth_kitti
from laserline.prep.kitti import KittiPrepOptions, kitti_frames, prep_kitti
from laserline.prep.nyu import NyuPrepOptions, prep_nyu
from laserline.prep.nyu_raw import NyuRawOptions, prep_nyu_raw
if not (data / "done").exists():  # the inputs, made once by the first tree
    synth_nyu(data / "nyu", frames=frames, seed=5)
    synth_kitti(data / "kitti", frames=max(4, frames // 2), seed=5)
    synth_nyu_raw(data / "raw", 2, max(2, frames // 2), 5, test_scenes=0)
    (data / "done").write_text("")
t = time.process_time()
prep_nyu(data / "nyu" / "nyu_depth_v2_labeled.mat", out / "nyu", NyuPrepOptions(shard_size=4, heights_m=(0.8, 0.4)),
         workers=1, progress=False)
prep_kitti(data / "kitti", out / "kitti", kitti_frames(data / "kitti", date="2011_09_26", drive="1"),
           KittiPrepOptions(shard_size=4), workers=1, progress=False)
raw = data / "raw"
prep_nyu_raw(raw, raw / "nyu_depth_v2_labeled.mat", out / "raw", NyuPrepOptions(split="all", shard_size=4), NyuRawOptions(),
             raw / "splits.mat", workers=1, progress=False)
fixture = Path(sys.argv[5]) / "fixtures" / "kitti" / "raw"
if fixture.exists():
    prep_kitti(fixture, out / "kitti-fixture", kitti_frames(fixture, date="2011_09_26", drive="0001"),
               KittiPrepOptions(shard_size=4), workers=1, progress=False)
shas = {str(p.relative_to(out)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(out.rglob("*.h5"))}
print(json.dumps({"cpu_s": time.process_time() - t, "shards": shas}))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--commit", required=True, help="the older commit to compare with (any git revision)")
    ap.add_argument("--frames", type=int, default=12)
    args = ap.parse_args()
    shared = REPO.parent / "shared"
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        old = tmp / "old-tree"
        r = subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", "-q", str(old), args.commit],
                           capture_output=True, text=True)
        if r.returncode:
            sys.exit(f"--commit {args.commit}: {r.stderr.strip() or 'git worktree add failed'}")
        try:
            results = {}
            for name, root in (("commit", old), ("today", REPO)):
                out = tmp / f"out-{name}"
                r = subprocess.run([sys.executable, "-c", CHILD, str(root), str(tmp / "data"), str(out), str(args.frames),
                                    str(shared)], capture_output=True, text=True)
                if r.returncode:
                    sys.exit(f"prep with the {name} tree failed:\n{r.stderr[-2000:]}")
                results[name] = json.loads(r.stdout.strip().splitlines()[-1])
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(old)], capture_output=True)
    a, b = results["commit"]["shards"], results["today"]["shards"]
    differ = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
    groups = sorted({k.split("/")[0] for k in a})
    print(f"{len(a)} shards ({', '.join(groups)}{'' if shared.exists() else '; no ../shared: the KITTI fixture left out'}) "
          f"from {args.commit} and from today's tree")
    print(f"identical bytes: {not differ}" + (f"; differ: {', '.join(differ)}" if differ else ""))
    print(f"CPU of the prep runs (one run each, indicative): {args.commit} {results['commit']['cpu_s']:.1f} s, "
          f"today {results['today']['cpu_s']:.1f} s")
    sys.exit(1 if differ else 0)


if __name__ == "__main__":
    main()

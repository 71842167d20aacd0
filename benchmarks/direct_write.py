"""Writing a shard's bytes: through the page cache (before) and with O_DIRECT
(records.direct_write, after), interleaved in one run: CPU ms (user + kernel) and wall ms per
file, fsync included. The files are kept until the end, as a prep's shards are (deleting each
one at once would hand its page-cache pages straight to the next).

    python benchmarks/direct_write.py [--mb 34] [--files 8]

34 MB is one 16-sample NYU shard. The kernel's cost of copying into the page cache depends on
the machine (on a VM it includes faulting in memory the host had taken back), hence both in
the same run.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import tempfile
import time

from laserline.records.direct_write import write_new_file_synced


def buffered(path: str, data: bytes) -> None:
    with open(path, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mb", type=float, default=34.0)
    ap.add_argument("--files", type=int, default=12)
    ap.add_argument("--dir", default=None, help="where to write (default: a temporary folder)")
    args = ap.parse_args()
    data = os.urandom(int(args.mb * 1e6))
    res: dict[str, list[tuple[float, float]]] = {"page cache": [], "O_DIRECT": []}
    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        for k in range(args.files):
            for name, write in (("page cache", buffered), ("O_DIRECT", write_new_file_synced)):
                path = os.path.join(tmp, f"{name[0]}{k}.bin")
                r0, w0 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
                write(path, data)
                r1, w1 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
                res[name].append((1000 * (r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime), 1000 * (w1 - w0)))
    print(f"{args.files} files of {args.mb:.0f} MB each, interleaved, medians (ms per file)")
    for name, rows in res.items():
        cpu, wall = statistics.median(r[0] for r in rows), statistics.median(r[1] for r in rows)
        print(f"{name:11s} cpu {cpu:7.1f}  wall {wall:7.1f}")
    cb, ca = (statistics.median(r[0] for r in res[n]) for n in res)
    wb, wa = (statistics.median(r[1] for r in res[n]) for n in res)
    print(f"O_DIRECT / page cache: cpu {ca / cb:.2f}x, wall {wa / wb:.2f}x")


if __name__ == "__main__":
    main()

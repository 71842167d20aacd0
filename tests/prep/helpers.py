"""Shared by the prep tests: shard checksums, and a prep command killed mid-run then resumed."""

import signal
import subprocess
import sys
import time

from laserline.records import file_sha256


def shas(directory):
    return {p.relative_to(directory).as_posix(): file_sha256(p) for p in sorted(directory.rglob("*.h5"))}


def kill_then_resume(args: list[str], tmp_path, kill_after_shard: int) -> tuple:
    """Run ``laserline ARGS`` uninterrupted into tmp_path/uninterrupted; run it again into
    tmp_path/killed, SIGKILL it once shard ``kill_after_shard`` exists, and run it once more to
    finish. Returns (uninterrupted dir, resumed dir, shards the resumed run reused)."""
    cmd = [sys.executable, "-c", "from laserline.cli import main; main()"]
    ref = tmp_path / "uninterrupted"
    subprocess.run(cmd + args + ["--out", str(ref)], check=True, capture_output=True)
    out = tmp_path / "killed"
    proc = subprocess.Popen(cmd + args + ["--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while not (out / f"shard-{kill_after_shard:05d}.h5").exists() and time.time() < deadline:
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (out / "manifest.json").exists(), "the run finished before it could be killed"
    assert (out / "manifest.partial.json").exists()
    done = subprocess.run(cmd + args + ["--out", str(out)], check=True, capture_output=True, text=True)
    assert "shards reused from an earlier run" in done.stdout
    reused = int(done.stdout.split("shards reused from an earlier run ")[1].split()[0])
    return ref, out, reused

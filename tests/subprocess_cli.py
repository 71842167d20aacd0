"""The real CLI in a subprocess, and the one-line refusal its faults must give (tests/faults, tests/model)."""

from __future__ import annotations

import subprocess
import sys

CLI = [sys.executable, "-c", "from laserline.cli import main; main()"]


def cli(*args, check_rc: int | None = None, preexec_fn=None, timeout: float = 300) -> subprocess.CompletedProcess:
    r = subprocess.run(
        CLI + [str(a) for a in args], capture_output=True, text=True, timeout=timeout, preexec_fn=preexec_fn
    )
    if check_rc is not None:
        assert r.returncode == check_rc, (r.returncode, r.stdout[-2000:], r.stderr[-2000:])
    return r


def one_error_line(r: subprocess.CompletedProcess) -> str:
    """The run failed with exit 2 and one line of error, no traceback."""
    assert r.returncode == 2, (r.returncode, r.stdout[-1500:], r.stderr[-1500:])
    assert "Traceback" not in r.stderr and "Traceback" not in r.stdout, r.stderr[-2000:]
    lines = [line for line in r.stderr.splitlines() if line.startswith("error:") or line.startswith("Error:")]
    assert len(lines) == 1, r.stderr[-2000:]
    return lines[0]

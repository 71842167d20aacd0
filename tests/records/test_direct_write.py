"""records.direct_write: the file holds exactly the bytes given, whichever path wrote it, and a
write that cannot complete is an OSError."""

import io
import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

from laserline.records.direct_write import DIRECT_MIN_BYTES, MemoryFile, memory_file, write_new_file_synced


@pytest.mark.parametrize("n", [0, 1, 4095, 4096, DIRECT_MIN_BYTES - 1, DIRECT_MIN_BYTES, DIRECT_MIN_BYTES + 1,
                               5 * DIRECT_MIN_BYTES + 12345, 40_000_001])
def test_the_file_holds_exactly_the_bytes(tmp_path, n):
    data = np.random.default_rng(n).bytes(n)
    path = tmp_path / "f.bin"
    path.write_bytes(b"x" * (n + 9000))  # an older, longer file is replaced, not left as a tail
    write_new_file_synced(path, data)
    assert path.read_bytes() == data


def test_a_file_system_without_o_direct_is_written_through_the_page_cache():
    shm = "/dev/shm"  # tmpfs refuses O_DIRECT
    if not os.path.isdir(shm) or not os.access(shm, os.W_OK):
        pytest.skip("no writable /dev/shm (tmpfs) on this machine")
    path = os.path.join(shm, f"laserline-direct-{os.getpid()}.bin")
    data = np.random.default_rng(1).bytes(3 * DIRECT_MIN_BYTES + 7)
    try:
        write_new_file_synced(path, data)
        with open(path, "rb") as fh:
            assert fh.read() == data
    finally:
        if os.path.exists(path):
            os.unlink(path)


@pytest.mark.skipif(sys.platform == "win32", reason="RLIMIT_FSIZE is POSIX")
def test_a_write_cut_short_by_a_size_limit_raises_file_too_large(tmp_path):
    # 1_500_007 bytes: not a multiple of the 4096-byte blocks, so the O_DIRECT write stops unaligned
    code = (
        "import resource, signal, sys\n"
        "from laserline.records.direct_write import write_new_file_synced\n"
        "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
        "resource.setrlimit(resource.RLIMIT_FSIZE, (1_500_007, 1_500_007))\n"
        "try:\n"
        f"    write_new_file_synced({str(tmp_path / 'big.bin')!r}, bytes(3_000_000))\n"
        "except OSError as exc:\n"
        "    print('OSError', exc.errno, exc.strerror); sys.exit(3)\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 3, r.stdout + r.stderr
    assert "File too large" in r.stdout


def test_a_memory_file_behaves_as_bytesio_under_seeks_writes_and_truncates():
    rng = np.random.default_rng(2)
    ours, theirs = MemoryFile(capacity=4096), io.BytesIO()
    for step in range(300):
        op = rng.integers(4)
        if op == 0:
            data = rng.bytes(int(rng.integers(0, 9000)))
            assert ours.write(data) == theirs.write(data)
        elif op == 1:
            pos = int(rng.integers(0, len(theirs.getvalue()) + 5000))  # also past the end: a gap of zeros
            assert ours.seek(pos) == theirs.seek(pos)
        elif op == 2:
            size = int(rng.integers(0, len(theirs.getvalue()) + 3000))
            ours.truncate(size), theirs.truncate(size)
        else:
            n = int(rng.integers(0, 5000))
            assert ours.read(n) == theirs.read(n)
        assert ours.tell() == theirs.tell(), step
    assert bytes(ours.getbuffer()) == theirs.getvalue()


def test_an_hdf5_file_built_in_a_memory_file_is_the_bytesio_one_and_reads_back(tmp_path):
    rng = np.random.default_rng(3)
    data = rng.normal(size=(3, 200, 300)).astype(np.float32)

    def build(target):
        with h5py.File(target, "w", libver=("earliest", "v110"), fs_strategy="none") as f:
            f.create_dataset("x", data=data, chunks=(1, 200, 300), compression="gzip", track_times=False)

    reference = io.BytesIO()
    build(reference)
    with memory_file() as mf:
        build(mf)
        assert bytes(mf.getbuffer()) == reference.getvalue()
        write_new_file_synced(tmp_path / "m.h5", mf)
    assert (tmp_path / "m.h5").read_bytes() == reference.getvalue()
    with h5py.File(tmp_path / "m.h5", "r") as f:
        np.testing.assert_array_equal(f["x"][()], data)
    with memory_file() as again:  # the process's file, returned empty for the next use
        assert len(again) == 0

"""records.direct_write: the file holds exactly the bytes given, whichever path wrote it, and a
write that cannot complete is an OSError."""

import errno
import io
import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

from laserline.records.direct_write import DIRECT_MIN_BYTES, MemoryFile, memory_file, write_new_file_synced


@pytest.mark.parametrize(
    "n",
    [
        0,
        1,
        4095,
        4096,
        DIRECT_MIN_BYTES - 1,
        DIRECT_MIN_BYTES,
        DIRECT_MIN_BYTES + 1,
        5 * DIRECT_MIN_BYTES + 12345,
        40_000_001,
    ],
)
def test_the_file_holds_exactly_the_bytes(tmp_path, n):
    data = np.random.default_rng(n).bytes(n)
    path = tmp_path / "f.bin"
    path.write_bytes(b"x" * (n + 9000))  # an older, longer file is replaced, not left as a tail
    write_new_file_synced(path, data)
    assert path.read_bytes() == data


def _refusing(monkeypatch, *, at_open=False, at_first_write=None, first_write_bytes=None):
    """Make this process's O_DIRECT behave as a file system that refuses it (at the open, or with
    errno at_first_write) or that writes only first_write_bytes on the first call."""
    from laserline.records import direct_write

    real_open, real_write = os.open, os.write
    direct_fds: set[int] = set()
    calls = {"writes": 0}

    def fake_open(path, flags, *args):
        if flags & os.O_DIRECT and at_open:
            raise OSError(errno.EINVAL, "Invalid argument")
        fd = real_open(path, flags, *args)
        if flags & os.O_DIRECT:
            direct_fds.add(fd)
        return fd

    def fake_write(fd, data):
        if fd in direct_fds:
            calls["writes"] += 1
            if calls["writes"] == 1 and at_first_write is not None:
                raise OSError(at_first_write, os.strerror(at_first_write))
            if calls["writes"] == 1 and first_write_bytes is not None:
                with memoryview(data)[:first_write_bytes] as part:
                    return real_write(fd, part)
        return real_write(fd, data)

    monkeypatch.setattr(direct_write.os, "open", fake_open)
    monkeypatch.setattr(direct_write.os, "write", fake_write)
    return calls


needs_o_direct = pytest.mark.skipif(not hasattr(os, "O_DIRECT"), reason="no O_DIRECT on this platform")


@needs_o_direct
@pytest.mark.parametrize(
    "refusal",
    [dict(at_open=True), dict(at_first_write=errno.EINVAL), dict(at_first_write=errno.EOPNOTSUPP)],
    ids=["open", "write-EINVAL", "write-EOPNOTSUPP"],
)
def test_a_file_system_that_refuses_o_direct_gets_the_same_bytes_through_the_page_cache(tmp_path, monkeypatch, refusal):
    data = np.random.default_rng(1).bytes(3 * DIRECT_MIN_BYTES + 7)
    path = tmp_path / "f.bin"
    path.write_bytes(b"y" * (len(data) + 5000))
    _refusing(monkeypatch, **refusal)
    write_new_file_synced(path, data)
    assert path.read_bytes() == data


@needs_o_direct
@pytest.mark.parametrize("first", [5000, 4096 * 3 + 1])
def test_a_short_unaligned_o_direct_write_is_finished_through_the_page_cache(tmp_path, monkeypatch, first):
    data = np.random.default_rng(2).bytes(2 * DIRECT_MIN_BYTES + 123)
    path = tmp_path / "f.bin"
    path.write_bytes(b"z" * (len(data) + 9000))  # an older, longer file: no stale tail may remain
    calls = _refusing(monkeypatch, first_write_bytes=first)
    with memory_file() as mf:
        mf.write(data)
        write_new_file_synced(path, mf)
    assert calls["writes"] == 1  # the O_DIRECT write stopped short, unaligned; the rest went buffered
    assert path.read_bytes() == data


def test_an_error_kept_by_the_caller_does_not_break_the_next_shard(tmp_path):
    """A failed write's traceback may keep views of the reused buffer alive: the next, larger
    file must still be written (the buffer grows without closing the old map)."""
    code = (
        "import resource, signal, sys\n"
        "from laserline.records.direct_write import memory_file, write_new_file_synced\n"
        "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
        "hard = resource.getrlimit(resource.RLIMIT_FSIZE)[1]\n"
        "resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, hard))  # the soft limit: raised again below\n"
        "kept = []\n"
        "try:\n"
        "    with memory_file() as mf:\n"
        "        mf.write(bytes(3_000_000)); write_new_file_synced(sys.argv[1] + '/a', mf)\n"
        "except OSError as exc:\n"
        "    kept.append(exc)\n"
        "resource.setrlimit(resource.RLIMIT_FSIZE, (hard, hard))\n"
        "with memory_file() as mf:\n"
        "    mf.write(b'x' * 48_000_000); write_new_file_synced(sys.argv[1] + '/b', mf)\n"
        "print('kept', len(kept), 'wrote', len(open(sys.argv[1] + '/b', 'rb').read()))\n"
    )
    r = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["kept", "1", "wrote", "48000000"]


@pytest.mark.skipif(not hasattr(os, "fork"), reason="no fork on this platform")
def test_a_forked_child_never_writes_into_the_parents_buffer():
    with memory_file() as mf:
        mf.write(b"PARENT----")
    pid = os.fork()
    if pid == 0:  # the child: its memory file is its own
        try:
            with memory_file() as mine:
                mine.write(b"CHILD-----")
        finally:
            os._exit(0)
    os.waitpid(pid, 0)
    with memory_file() as again:
        again.seek(0)
        assert bytes(again._map[:10]) == b"PARENT----"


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

"""DatasetWriter is crash-safe: SIGKILL at any instant leaves a recording that resumes.

The writer process is killed for real (SIGKILL): deterministically inside a segment's HDF5
write and between its fsync and its rename (the two places where a one-file HDF5 append
would be torn), and at a random instant of a stream of appends.
"""

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from assemblykit.data import Dataset, DatasetWriter, load_dataset
from assemblykit.errors import FormatError

N_BATCHES = 8


def _batch(i: int) -> Dataset:
    rng = np.random.default_rng(i)
    n = 1 + i % 3
    return Dataset(
        X=rng.normal(size=(n, 2, 16)).astype(np.float32),
        y=np.full(n, i % 2, dtype=np.int64),
        class_names=("c0", "c1"),
        targets=rng.normal(size=(n, 2)).astype(np.float32),
        groups=np.full(n, i),
        split=np.array(["train", "test"] * 2)[:n],
        channel_names=("a", "b"),
        meta={"task": "test"},
    )


def _expected(k: int) -> Dataset:
    return Dataset.concat([_batch(i) for i in range(k)])


def _assert_same(a: Dataset, b: Dataset) -> None:
    for name in ("X", "y", "targets", "groups", "split"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.channel_names == b.channel_names and a.meta == b.meta


_WRITER = textwrap.dedent(
    """
    import os, signal, sys, time
    import assemblykit.data._store as st
    sys.path.insert(0, {testdir!r})
    from test_store_resume import _batch
    from assemblykit.data import DatasetWriter

    out, where, at, n = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
    w = DatasetWriter(out, _batch(0))

    def die():
        os.kill(os.getpid(), signal.SIGKILL)

    if where == "field":  # inside the HDF5 write of segment `at`, one field written
        import h5py
        create = h5py.Group.create_dataset
        def create_then_die(self, name, *a, **k):
            d = create(self, name, *a, **k)
            if len(w.done_keys) == at and name == "y" and ".tmp-" in self.file.filename:
                self.file.flush()
                die()
            return d
        h5py.Group.create_dataset = create_then_die
    elif where == "rename":  # segment `at` written and fsync'ed, not yet renamed
        replace = os.replace
        def die_before_rename(src, dst):
            if len(w.done_keys) == at and str(dst).endswith(".h5"):
                die()
            replace(src, dst)
        st.os.replace = die_before_rename
    elif where == "join":  # close(): the joined file written, not yet renamed into place
        replace = os.replace
        def die_before_rename(src, dst):
            if str(dst) == out:
                die()
            replace(src, dst)
        st.os.replace = die_before_rename
    for i in range(n):
        w.append(_batch(i), key=f"b{{i}}")
    if where == "stream":
        time.sleep(60)  # the test kills it before
    w.close()
    """
)


def _writer(tmp_path, where: str, at: int, n: int = N_BATCHES) -> subprocess.Popen:
    script = _WRITER.format(testdir=os.path.dirname(__file__))
    out = tmp_path / "rec.h5"
    return subprocess.Popen(
        [sys.executable, "-c", script, str(out), where, str(at), str(n)],
        stderr=subprocess.PIPE,
        text=True,
    )


def _resume_and_check(tmp_path, kept: int | None = None, total: int = N_BATCHES) -> int:
    """Reopen after the kill: the whole batches are there, the torn one is not; finish."""
    out = tmp_path / "rec.h5"
    partial = tmp_path / "rec.h5.partial"
    assert not out.exists() and partial.is_dir()
    w = DatasetWriter(out, _batch(0))
    k = len(w.done_keys)
    if kept is not None:
        assert k == kept
    assert w.done_keys == {f"b{i}" for i in range(k)}
    assert not list(partial.glob(".*tmp*"))  # the torn tail was detected and dropped
    _assert_same(load_dataset(partial), _expected(k))  # what a rerun would see
    assert len(w) == len(_expected(k))
    for i in range(total):
        w.append(_batch(i), key=f"b{i}")  # finished ones are skipped
    w.close()
    assert not partial.exists()
    back = load_dataset(out)
    _assert_same(back, _expected(total))
    return k


@pytest.mark.parametrize("where", ["field", "rename"])
def test_sigkill_inside_an_append_leaves_a_resumable_recording(tmp_path, where):
    p = _writer(tmp_path, where, at=3)
    _, err = p.communicate(timeout=60)
    assert p.returncode == -signal.SIGKILL, err
    # the kill left a torn segment under a temporary name; resuming drops it
    assert list((tmp_path / "rec.h5.partial").glob(".*.tmp-*"))
    _resume_and_check(tmp_path, kept=3)


def test_sigkill_while_closing_keeps_the_recording_and_a_rerun_joins_it(tmp_path):
    p = _writer(tmp_path, "join", at=-1)
    _, err = p.communicate(timeout=60)
    assert p.returncode == -signal.SIGKILL, err
    assert list(tmp_path.glob(".rec.h5.tmp-*"))  # the joined file that was not renamed
    _resume_and_check(tmp_path, kept=N_BATCHES)
    assert not list(tmp_path.glob(".rec.h5.tmp-*")) and not list(tmp_path.glob("*.done-*"))


def test_sigkill_at_a_random_instant_of_a_stream_of_appends(tmp_path):
    partial = tmp_path / "rec.h5.partial"
    total = 300  # far more than get written before the kill
    p = _writer(tmp_path, "stream", at=-1, n=total)
    t0 = time.monotonic()
    while len(list(partial.glob("[0-9]*.h5"))) < 5:  # poll: kill while it appends
        assert p.poll() is None, p.stderr.read()
        assert time.monotonic() - t0 < 60
        time.sleep(0.002)
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=30)
    assert p.returncode == -signal.SIGKILL
    k = _resume_and_check(tmp_path, total=total)
    assert 5 <= k < total


def test_a_partial_file_of_the_one_file_layout_is_resumed(tmp_path):
    import h5py

    out = tmp_path / "old.h5"
    full = _expected(2)
    full.save(out)
    with h5py.File(out, "a") as f:  # what the one-file writer kept: fields + /_keys
        f.create_dataset("_keys", data=np.array(["b0", "b1"], dtype=object),
                         dtype=h5py.string_dtype())  # fmt: skip
    os.replace(out, tmp_path / "old.h5.partial")
    w = DatasetWriter(out, _batch(0))
    assert w.done_keys == {"b0", "b1"} and len(w) == len(full)
    for i in range(N_BATCHES):
        w.append(_batch(i), key=f"b{i}")
    w.close()
    _assert_same(load_dataset(out), _expected(N_BATCHES))


def test_corrupt_segment_is_a_clear_error_naming_it(tmp_path):
    out = tmp_path / "rec.h5"
    w = DatasetWriter(out, _batch(0))
    w.append(_batch(0), key="b0")
    w.append(_batch(1), key="b1")
    w.close(finalize=False)
    seg = tmp_path / "rec.h5.partial" / "000001.h5"
    seg.write_bytes(seg.read_bytes()[:100])  # damaged outside the writer
    with pytest.raises(FormatError, match="000001.h5.*delete it"):
        DatasetWriter(out, _batch(0))
    with pytest.raises(FormatError, match="000001.h5"):
        load_dataset(tmp_path / "rec.h5.partial")


def test_recorded_state_reads_headers_of_a_partial_folder_and_a_file(tmp_path):
    from assemblykit.data._store import recorded_state

    out = tmp_path / "rec.h5"
    w = DatasetWriter(out, _batch(0))
    partial = tmp_path / "rec.h5.partial"
    assert recorded_state(partial) == ({"task": "test"}, 0)  # header only, nothing recorded
    for i in range(3):
        w.append(_batch(i), key=f"b{i}")
    w.close(finalize=False)
    assert recorded_state(partial) == ({"task": "test"}, len(_expected(3)))
    w = DatasetWriter(out, _batch(0))
    w.close()
    assert recorded_state(out) == ({"task": "test"}, len(_expected(3)))

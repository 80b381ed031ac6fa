"""Interrupted work: SIGINT / SIGTERM / SIGKILL during `simulate`, `bench`, `tune`.

Every command runs as the real CLI in a subprocess. It is stopped either through the
journal's test hook (``AK_TEST_STOP_AFTER=N``: the process sends itself the signal after
its N-th finished unit, through the real handler) or from outside once the run's files
show a finished unit (polled, no racing sleeps). The rerun of the same command must end
with results equal to an uninterrupted run's, array for array and number for number
(timings and paths apart).
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from assemblykit._resume import (
    Interrupted,
    Journal,
    config_key,
    find_unfinished,
    interruptible,
)
from assemblykit.data import Dataset
from assemblykit.errors import ConfigError
from assemblykit.sim.peg import PegConfig, simulate_peg, traces_path

PEG = PegConfig(
    approach_height_mm=0.3, descent_speed_mm_s=1.0, hold_ms=100.0, settle_ms=100.0,
    positions_mm=((0.0, 0.0), (8.0, -8.0), (-12.0, 0.0), (4.0, 4.0), (-4.0, 8.0), (0.0, -12.0)),
)  # fmt: skip
N_EPISODES = 6
# per-run facts, not results: wall time and what this call simulated, the traces' path
_RUN_META = ("wall_seconds", "realtime_factor", "sim_seconds", "traces", "run_dir")
_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}


def _cmd(args: list[str]) -> list[str]:
    return [sys.executable, "-c", "from assemblykit.cli import app; app()", *map(str, args)]


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("AK_TEST_")}
    return {**env, **_ENV, **extra}


def _run(args, **env) -> subprocess.CompletedProcess:
    return subprocess.run(_cmd(args), env=_env(**env), capture_output=True, text=True, timeout=300)


def _assert_interrupted(res, signum: int, done: int, total: int, what: str) -> None:
    name = signal.Signals(signum).name
    assert res.returncode == 128 + signum, res.stderr
    assert (
        f"interrupted ({name}): {done} of {total} {what} done; rerun the same command to resume"
        in res.stderr
    ), res.stderr
    assert "Traceback" not in res.stderr, res.stderr


# ---- simulate peg --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def peg_ref(tmp_path_factory):
    """An uninterrupted run of the same config (and the TOML the CLI runs take)."""
    d = tmp_path_factory.mktemp("peg_ref")
    toml = d / "peg.toml"
    toml.write_text(tomli_w.dumps(PEG.to_dict()))
    out = d / "peg.h5"
    simulate_peg(PEG, out, progress=False, verbose=False)
    return toml, out


def _simulate(out: Path, toml: Path) -> list[str]:
    return ["simulate", "peg", "--out", out, "--config", toml, "--no-progress", "--workers", "1"]


def _assert_same_peg(a: Path, b: Path) -> None:
    for pa, pb in ((a, b), (traces_path(a), traces_path(b))):
        da, db = Dataset.load(pa), Dataset.load(pb)
        for name in ("X", "y", "targets", "groups", "lengths"):
            va, vb = getattr(da, name), getattr(db, name)
            assert (va is None) == (vb is None), name
            if va is not None:
                np.testing.assert_array_equal(va, vb, err_msg=f"{pb.name}: {name}")
        ma = {k: v for k, v in da.meta.items() if k not in _RUN_META}
        mb = {k: v for k, v in db.meta.items() if k not in _RUN_META}
        assert ma == mb
        assert (da.channel_names, da.class_names) == (db.channel_names, db.class_names)


def _segments(out: Path) -> int:
    return len(list(traces_path(out).with_name(traces_path(out).name + ".partial").glob("0*.h5")))


def test_simulate_sigterm_keeps_finished_episodes_and_rerun_equals_uninterrupted(peg_ref, tmp_path):
    toml, ref = peg_ref
    out = tmp_path / "peg.h5"
    res = _run(_simulate(out, toml), AK_TEST_STOP_AFTER="2")
    _assert_interrupted(res, signal.SIGTERM, 2, N_EPISODES, "episodes")
    assert not out.exists() and not traces_path(out).exists()  # no half-written output
    assert _segments(out) == 2
    res = _run(_simulate(out, toml))
    assert res.returncode == 0, res.stderr
    # only the 4 missing episodes were simulated in the rerun
    assert 0 < Dataset.load(out).meta["sim_seconds"] < Dataset.load(ref).meta["sim_seconds"]
    assert not traces_path(out).with_name(traces_path(out).name + ".partial").exists()
    _assert_same_peg(ref, out)


@pytest.mark.parametrize("signum", [signal.SIGKILL])
def test_simulate_killed_from_outside_resumes_to_the_same_dataset(peg_ref, tmp_path, signum):
    toml, ref = peg_ref
    out = tmp_path / "peg.h5"
    p = subprocess.Popen(
        _cmd(_simulate(out, toml)), env=_env(), stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    t0 = time.monotonic()
    while _segments(out) < 1:  # an episode is on disk: the run is midway
        assert p.poll() is None, p.communicate()
        assert time.monotonic() - t0 < 120
        time.sleep(0.01)
    p.send_signal(signum)
    _, err = p.communicate(timeout=120)
    if signum == signal.SIGKILL:
        assert p.returncode == -signal.SIGKILL
    else:
        assert p.returncode == 130 and "Traceback" not in err, err
        assert "episodes done; rerun the same command to resume" in err
    assert not out.exists()
    kept = _segments(out)
    assert 1 <= kept < N_EPISODES
    res = _run(_simulate(out, toml))
    assert res.returncode == 0, res.stderr
    _assert_same_peg(ref, out)


def _toy_episode(p):
    time.sleep(p.get("sleep", 0.0))  # long enough that a stop finds episodes not started
    rng = np.random.default_rng(p["seed"])
    return Dataset(X=rng.normal(size=(1, 1, 8)).astype(np.float32), groups=np.array([p["seed"]]))


def test_workers_drain_the_running_episodes_on_a_stop_and_resume(tmp_path, monkeypatch, capsys):
    from assemblykit.sim.record import run_episodes

    params = [{"seed": s, "sleep": 0.2} for s in range(12)]
    run_episodes(_toy_episode, [{"seed": s} for s in range(12)], out=tmp_path / "ref.h5",
                 progress=False)  # fmt: skip
    out = tmp_path / "run.h5"
    monkeypatch.setenv("AK_TEST_STOP_AFTER", "1")
    with pytest.raises(Interrupted) as info:
        run_episodes(_toy_episode, params, out=out, workers=2, progress=False)
    kept = len(Dataset.load(out.with_name("run.h5.partial")))
    assert 1 <= kept < 12 and info.value.done == kept  # the running ones were kept too
    assert f"{kept} of 12 episodes done" in capsys.readouterr().err
    monkeypatch.delenv("AK_TEST_STOP_AFTER")
    run_episodes(_toy_episode, params, out=out, workers=2, progress=False)
    np.testing.assert_array_equal(Dataset.load(out).X, Dataset.load(tmp_path / "ref.h5").X)


# ---- bench ---------------------------------------------------------------------------------

_TIMING = ("seconds", "response_ms")


def _numbers(doc, drop=("run_dir",)):
    """The result document without timings and paths (compared exactly)."""
    if isinstance(doc, dict):
        return {
            k: _numbers(v, drop)
            for k, v in doc.items()
            if k not in drop and not any(t in k for t in _TIMING)
        }
    if isinstance(doc, list):
        return [_numbers(v, drop) for v in doc]
    return doc


@pytest.fixture(scope="module")
def series_path(tmp_path_factory):
    rng = np.random.default_rng(0)
    n = 60
    y = np.arange(n) % 3
    X = rng.normal(size=(n, 1, 24)).astype(np.float32) + y[:, None, None] * 0.6
    path = tmp_path_factory.mktemp("bench") / "toy.h5"
    Dataset(X=X, y=y, class_names=("a", "b", "c"), meta={"name": "toy"}).save(path)
    return path


def _bench(dataset: Path, out: Path) -> list[str]:
    return [
        "bench", "--dataset", dataset, "--model", "random-forest:n_estimators=5",
        "--model", "random-forest:n_estimators=9", "--split", "stratified", "--seeds", "2",
        "--out", out, "--json",
    ]  # fmt: skip


def test_bench_sigint_after_a_fit_keeps_it_and_rerun_gives_identical_metrics(series_path, tmp_path):
    from assemblykit.tasks.bench import BenchConfig, run_bench

    ref = run_bench(
        BenchConfig(dataset=str(series_path), models=["random-forest:n_estimators=5",
                    "random-forest:n_estimators=9"], split="stratified", seeds=2,
                    out=str(tmp_path / "ref")),
        progress=False,
    )  # fmt: skip
    root = tmp_path / "runs"
    res = _run(_bench(series_path, root), AK_TEST_STOP_AFTER="1", AK_TEST_STOP_SIGNAL="INT")
    _assert_interrupted(res, signal.SIGINT, 1, 4, "fits")
    (run,) = list(root.glob("toy/*"))
    assert not (run / "metrics.json").exists() and (run / "results.csv").exists()
    assert not list(run.glob(".*tmp*"))
    first = Journal(run, key=json.loads((run / "journal.jsonl").read_text().split("\n")[0])["key"])
    assert list(first.done()) == ["random-forest:n_estimators=5 seed 0"]

    res = _run(_bench(series_path, root))
    assert res.returncode == 0, res.stderr
    assert f"resuming {run}: 1 of 4 fits done" in res.stderr
    assert list(root.glob("toy/*")) == [run]  # the same run directory, finished
    doc = json.loads(res.stdout)
    assert doc["run_dir"] == str(run)
    assert _numbers(doc) == _numbers(ref)
    assert _numbers(json.loads((run / "metrics.json").read_text())) == _numbers(ref)
    # the first fit was kept, not refitted: its timing is the journalled one
    kept = first.get("random-forest:n_estimators=5 seed 0")["row"]
    assert doc["models"][0]["fit_seconds_per_seed"][0] == kept["fit_seconds"]
    # a finished run is not resumed: the same command again makes a new run directory
    assert Journal(run, key=first.key).complete


def _regression_data(path, seed):
    """A 40-sample, two-target regression dataset saved at ``path``: ``(path, X, targets)``."""
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(40, 1, 16)).astype(np.float32)
    targets = np.stack([X[:, 0, :8].mean(1), X[:, 0, 8:].mean(1)], 1).astype(np.float32)
    Dataset(X=X, targets=targets, target_names=("u", "v"), meta={"name": "reg"}).save(path)
    return path, X, targets


def test_regression_bench_interrupted_in_process_resumes_to_identical_metrics(
    tmp_path, monkeypatch, capsys
):
    from assemblykit.tasks.bench import BenchConfig, run_bench

    path, X, targets = _regression_data(tmp_path / "reg.h5", seed=1)
    spec = "dnn-regression:hidden_units=16,max_epochs=3"

    def cfg(out):
        return BenchConfig(dataset=str(path), models=[spec], split="random", seeds=3,
                           device="cpu", out=str(tmp_path / out), figures=False)  # fmt: skip

    ref = run_bench(cfg("ref"), progress=False)
    monkeypatch.setenv("AK_TEST_STOP_AFTER", "2")
    with pytest.raises(Interrupted) as info:
        run_bench(cfg("runs"), progress=False)
    assert info.value.code == 143 and (info.value.done, info.value.total) == (2, 3)
    assert "interrupted (SIGTERM): 2 of 3 fits done" in capsys.readouterr().err
    monkeypatch.delenv("AK_TEST_STOP_AFTER")
    doc = run_bench(cfg("runs"), progress=False)
    assert "resuming" in capsys.readouterr().err
    assert _numbers(doc) == _numbers(ref)
    assert doc["models"][0]["mae_u_per_seed"] == ref["models"][0]["mae_u_per_seed"]

    # the dataset written again (same bytes, new mtime: regenerated on another machine)
    # resumes an interrupted run; changed bytes are a new run
    data = path.read_bytes()
    monkeypatch.setenv("AK_TEST_STOP_AFTER", "1")
    with pytest.raises(Interrupted):
        run_bench(cfg("again"), progress=False)
    monkeypatch.delenv("AK_TEST_STOP_AFTER")
    path.unlink()
    path.write_bytes(data)
    os.utime(path, ns=(1, 1))
    doc = run_bench(cfg("again"), progress=False)
    assert "resuming" in capsys.readouterr().err and _numbers(doc) == _numbers(ref)
    monkeypatch.setenv("AK_TEST_STOP_AFTER", "1")
    with pytest.raises(Interrupted):
        run_bench(cfg("changed"), progress=False)
    monkeypatch.delenv("AK_TEST_STOP_AFTER")
    capsys.readouterr()
    Dataset(X=X, targets=-targets, target_names=("u", "v"), meta={"name": "reg"}).save(path)
    run_bench(cfg("changed"), progress=False)
    assert "resuming" not in capsys.readouterr().err


def test_bench_resumes_on_the_same_samples_in_other_bytes_and_rekeys_old_journals(
    tmp_path, monkeypatch, capsys, reencode_h5
):
    # another h5py writes the same samples to other bytes: an interrupted run resumes on
    # them; a journal of the file-bytes key scheme (before session 15) is rekeyed and resumed
    from assemblykit._resume import read_journal_key
    from assemblykit.tasks.bench import BenchConfig, run_bench, run_key

    path, _, _ = _regression_data(tmp_path / "reg.h5", seed=2)

    def cfg(out):
        return BenchConfig(dataset=str(path), models=["dnn-regression:hidden_units=8,max_epochs=2"],
                           split="random", seeds=3, device="cpu", out=str(tmp_path / out),
                           figures=False)  # fmt: skip

    def interrupted(out):
        monkeypatch.setenv("AK_TEST_STOP_AFTER", "1")
        with pytest.raises(Interrupted):
            run_bench(cfg(out), progress=False)
        monkeypatch.delenv("AK_TEST_STOP_AFTER")
        capsys.readouterr()
        (run,) = list((tmp_path / out).glob("*/*"))
        return run

    ref = run_bench(cfg("ref"), progress=False)
    run = interrupted("old")
    journal = run / "journal.jsonl"
    lines = journal.read_text().split("\n")
    head = json.loads(lines[0])
    assert head["key"] == run_key(cfg("old"))
    head["key"] = run_key(cfg("old"), legacy=True)  # as written before session 15
    journal.write_text("\n".join([json.dumps(head), *lines[1:]]))
    doc = run_bench(cfg("old"), progress=False)
    err = capsys.readouterr().err
    assert "rekeyed" in err and "resuming" in err and doc["run_dir"] == str(run)
    assert _numbers(doc) == _numbers(ref) and read_journal_key(run) == run_key(cfg("old"))

    run = interrupted("reencoded")
    copy = tmp_path / "copy.h5"
    reencode_h5(path, copy)  # contiguous, uncompressed
    assert copy.read_bytes() != path.read_bytes()
    copy.replace(path)
    doc = run_bench(cfg("reencoded"), progress=False)
    assert "resuming" in capsys.readouterr().err and doc["run_dir"] == str(run)
    assert _numbers(doc) == _numbers(ref)


# ---- tune ----------------------------------------------------------------------------------


def _tune(dataset: Path, out: Path, *extra) -> list[str]:
    return ["tune", "--dataset", dataset, "--trials", "2", "--epochs", "2", "--window", "5",
            "--device", "cpu", "--out", out, "--json", "--workers", "1", *extra]  # fmt: skip


def test_tune_sigterm_after_a_trial_and_resume_gives_identical_results(peg_ref, tmp_path):
    from assemblykit.tasks.tune import TuneConfig, run_tune

    _, data = peg_ref
    cfg = TuneConfig(dataset=str(data), trials=2, epochs=2, window=5, device="cpu",
                     out=str(tmp_path / "ref"))  # fmt: skip
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as in the CLI runs (OMP_NUM_THREADS=1): same float sums
    try:
        ref_doc = run_tune(cfg, progress=False)
    finally:
        torch.set_num_threads(threads)
    root = tmp_path / "runs"
    res = _run(_tune(data, root), AK_TEST_STOP_AFTER="1")
    _assert_interrupted(res, signal.SIGTERM, 1, 2, "trials")
    (run,) = list(root.glob("tune-*/*"))
    assert not (run / "metrics.json").exists() and not (run / "best.json").exists()
    kept = Journal(run, key=json.loads((run / "journal.jsonl").read_text().split("\n")[0])["key"])
    assert list(kept.done()) == ["trial 0"]

    res = _run(_tune(data, root, "--resume", run))
    assert res.returncode == 0, res.stderr
    assert "1 of 2 trials done" in res.stderr
    doc = json.loads(res.stdout)
    assert _numbers(doc) == _numbers(ref_doc)
    assert doc["best"] == ref_doc["best"]
    assert [r["value"] for r in doc["trials"]] == [r["value"] for r in ref_doc["trials"]]
    # trial 0 was replayed from the journal, not refitted (its timing is the kept one)
    assert doc["trials"][0]["seconds"] == kept.get("trial 0")["seconds"]
    # resuming a directory that holds another configuration is refused clearly
    with pytest.raises(ConfigError, match="another configuration"):
        run_tune(TuneConfig.from_dict({**cfg.to_dict(), "seed": 1}), progress=False, run_dir=run)


# ---- the journal itself ----------------------------------------------------------------------


def _assemble(out: Path) -> list[str]:
    return ["assemble", "peg", "--strategy", "spiral", "--strategy", "straight-descent",
            "--trials", "3", "--time-limit", "1.5", "--no-gif", "--workers", "1",
            "--out", out, "--json"]  # fmt: skip


def _trial_rows(run: Path) -> list[dict]:
    import csv

    timing = ("wall_seconds",)
    with open(run / "results.csv", newline="") as fh:
        return [{k: v for k, v in r.items() if k not in timing} for r in csv.DictReader(fh)]


def test_assemble_sigterm_after_a_trial_keeps_it_and_rerun_gives_identical_trials(tmp_path):
    ref = _run(_assemble(tmp_path / "ref"))
    assert ref.returncode == 0, ref.stderr
    ref_run = Path(json.loads(ref.stdout)["run_dir"])

    res = _run(_assemble(tmp_path / "out"), AK_TEST_STOP_AFTER="1")
    _assert_interrupted(res, signal.SIGTERM, 1, 3, "trials")
    res = _run(_assemble(tmp_path / "out"))
    assert res.returncode == 0, res.stderr
    assert "1 of 3 trials done before" in res.stderr
    run = Path(json.loads(res.stdout)["run_dir"])
    assert run.parent == tmp_path / "out" / "assemble-peg"  # the interrupted run, resumed
    assert len(list(run.parent.iterdir())) == 1
    assert _trial_rows(run) == _trial_rows(ref_run)  # every trial as in the uninterrupted run


def test_journal_round_trips_results_exactly_and_drops_a_torn_tail(tmp_path):
    key = config_key({"a": 1, "b": [1.5, 2]})
    assert key == config_key({"b": [1.5, 2], "a": 1})
    j = Journal(tmp_path, key=key, total=3)
    arr = np.array([[0.1, np.nan], [np.inf, -1e-30]], dtype=np.float32)
    j.record("u0", {"x": arr, "v": 0.1 + 0.2, "n": np.int64(3), "s": "ok"})
    j.record("u1", [1, 2])
    with open(j.path, "ab") as fh:  # a kill in the middle of the next line
        fh.write(b'{"unit":"u2","result":{"x":[1,')
    back = Journal(tmp_path, key=key)
    assert list(back.done()) == ["u0", "u1"] and "u2" not in back
    r = back.get("u0")
    assert r["x"].dtype == np.float32 and r["x"].shape == (2, 2)
    np.testing.assert_array_equal(r["x"], arr)
    assert r["v"] == 0.1 + 0.2 and r["n"] == 3
    back.record("u2", None)  # appends after the dropped tail
    assert list(Journal(tmp_path, key=key).done()) == ["u0", "u1", "u2"]
    with pytest.raises(ConfigError, match="another configuration"):
        Journal(tmp_path, key="0" * 16)
    with pytest.raises(TypeError, match="journal"):
        back.record("u3", object())
    assert "u3" not in Journal(tmp_path, key=key)


def test_find_unfinished_and_interrupted_exit_codes(tmp_path):
    a = Journal(tmp_path / "x" / "1", key="k")
    Journal(tmp_path / "x" / "2", key="other")
    assert find_unfinished(tmp_path, "k") == a.run_dir
    a.finish()
    assert find_unfinished(tmp_path, "k") is None
    exc = Interrupted(signal.SIGINT, 2, 5, "fits")
    assert exc.code == 130 and isinstance(exc, SystemExit)
    assert str(exc) == "interrupted (SIGINT): 2 of 5 fits done; rerun the same command to resume"
    assert Interrupted(signal.SIGTERM, 0, None).code == 143


def test_guard_stops_after_the_current_unit_and_restores_handlers(monkeypatch, capsys):
    before = signal.getsignal(signal.SIGTERM)
    done = []
    with pytest.raises(Interrupted) as info:
        with interruptible(total=5, what="units") as guard:
            for i in range(5):
                if i == 2:
                    os.kill(os.getpid(), signal.SIGTERM)  # arrives during unit 2
                done.append(i)
                guard.step()
    assert done == [0, 1, 2] and info.value.code == 143
    assert "interrupted (SIGTERM): 3 of 5 units done" in capsys.readouterr().err
    assert signal.getsignal(signal.SIGTERM) is before


def test_a_signal_after_the_last_unit_is_redelivered_or_ends_a_complete_run(capsys):
    seen = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: seen.append(signum))
    try:
        with interruptible(total=1) as guard:
            guard.step()
            os.kill(os.getpid(), signal.SIGINT)  # while the outputs are written
        assert seen == [signal.SIGINT]  # sent again to the handler the guard had replaced
        with pytest.raises(Interrupted) as info:
            with interruptible(total=1, late="complete") as guard:
                guard.step()
                os.kill(os.getpid(), signal.SIGINT)
        assert info.value.complete and info.value.code == 130
        assert "the run is complete" in capsys.readouterr().err
    finally:
        signal.signal(signal.SIGINT, previous)

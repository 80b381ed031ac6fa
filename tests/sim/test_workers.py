"""Scale-out: ``--workers auto`` resolves to the usable CPUs, and 1 vs 2 worker processes
give identical data (``simulate peg``) and identical searches (``tune``, both samplers)."""

import os

import numpy as np
import optuna
import pytest
from typer.testing import CliRunner

from assemblykit.cli import app
from assemblykit.data import Dataset
from assemblykit.errors import ConfigError
from assemblykit.sim.peg import PegConfig, simulate_peg, traces_path
from assemblykit.sim.record import available_cpus, resolve_workers
from assemblykit.tasks import tune as tune_mod
from assemblykit.tasks.tune import TuneConfig, run_tune, suggest, trial_waves

PEG = PegConfig(
    approach_height_mm=0.3, descent_speed_mm_s=1.0, hold_ms=100.0, settle_ms=100.0,
    positions_mm=((0.0, 0.0), (8.0, -8.0), (-12.0, 0.0), (4.0, 4.0)),
)  # fmt: skip
# per-run facts, not results
_RUN_META = ("wall_seconds", "realtime_factor", "sim_seconds", "traces", "run_dir", "workers")


def test_resolve_workers_auto_is_the_affinity_mask_and_bad_values_are_refused():
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    assert available_cpus() == cpus
    assert resolve_workers("auto") == resolve_workers(None) == resolve_workers(" AUTO ") == cpus
    assert resolve_workers(3) == 3 and resolve_workers("2") == 2
    for bad in (0, -1, 1.5, True, "0", "many", "2.0", ""):
        with pytest.raises(ConfigError, match="workers must be 'auto'"):
            resolve_workers(bad)


def test_cli_workers_option_rejects_a_bad_value_before_any_work(tmp_path):
    res = CliRunner().invoke(
        app, ["simulate", "peg", "--out", str(tmp_path / "p.h5"), "--workers", "0"]
    )
    assert res.exit_code == 2 and "workers must be 'auto'" in res.output
    assert not list(tmp_path.iterdir())
    res = CliRunner().invoke(
        app, ["tune", "--dataset", str(tmp_path / "none.h5"), "--workers", "x", "--out",
              str(tmp_path / "runs")],
    )  # fmt: skip
    assert res.exit_code == 2 and "--workers" in res.output and not list(tmp_path.iterdir())


def test_cli_workers_auto_prints_the_resolved_count(tmp_path):
    toml = tmp_path / "one.toml"
    toml.write_text(
        "positions_mm = [[0.0, 0.0]]\nhold_ms = 100.0\nsettle_ms = 100.0\n"
        "approach_height_mm = 0.3\ndescent_speed_mm_s = 1.0\n"
    )
    res = CliRunner().invoke(
        app, ["simulate", "peg", "--out", str(tmp_path / "p.h5"), "--config", str(toml),
              "--no-progress"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    assert f"1 episodes, physics step 1 ms, {available_cpus()} worker(s)" in res.output
    assert f"in this run, {available_cpus()} worker(s))" in res.output


def _same_dataset(a: Dataset, b: Dataset) -> None:
    for name in ("X", "y", "targets", "groups", "lengths"):
        va, vb = getattr(a, name), getattr(b, name)
        assert (va is None) == (vb is None), name
        if va is not None:
            np.testing.assert_array_equal(va, vb, err_msg=name)
    assert {k: v for k, v in a.meta.items() if k not in _RUN_META} == {
        k: v for k, v in b.meta.items() if k not in _RUN_META
    }


@pytest.fixture(scope="module")
def peg_runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("workers")
    one = simulate_peg(PEG, d / "w1.h5", workers=1, progress=False, verbose=False)
    two = simulate_peg(PEG, d / "w2.h5", workers=2, progress=False, verbose=False)
    return d, one, two


def test_simulate_peg_with_one_and_two_workers_writes_identical_data(peg_runs):
    d, one, two = peg_runs
    assert (one.meta["workers"], two.meta["workers"]) == (1, 2)
    assert len(one) == 4 and np.ptp(one.X[:, 2]) > 0  # real contact forces, not a constant
    _same_dataset(one, two)
    _same_dataset(Dataset.load(d / "w1.h5"), Dataset.load(d / "w2.h5"))
    _same_dataset(Dataset.load(traces_path(d / "w1.h5")), Dataset.load(traces_path(d / "w2.h5")))


def _numbers(doc):
    """The result document without timings and paths (compared exactly)."""
    if isinstance(doc, dict):
        return {k: _numbers(v) for k, v in doc.items() if k != "run_dir" and "seconds" not in k}
    if isinstance(doc, list):
        return [_numbers(v) for v in doc]
    return doc


@pytest.mark.parametrize("sampler", ["random", "tpe"])
def test_tune_with_one_and_two_workers_gives_identical_trials_and_best(
    peg_runs, tmp_path, monkeypatch, sampler
):
    d, _, _ = peg_runs
    # two TPE start-up trials, then one at a time: both kinds of wave in 3 trials (the
    # start-up count is read in this process only; workers just fit)
    monkeypatch.setattr(tune_mod, "TPE_STARTUP", 2)
    cfg = TuneConfig(dataset=str(d / "w1.h5"), trials=3, epochs=2, window=5, per_episode=3,
                     sampler=sampler, device="cpu", out=str(tmp_path))  # fmt: skip
    assert trial_waves(sampler, 3) == ([3] if sampler == "random" else [2, 1])
    one = run_tune(cfg, workers=1, progress=False, run_dir=tmp_path / "w1")
    two = run_tune(cfg, workers=2, progress=False, run_dir=tmp_path / "w2")
    assert len(one["trials"]) == 3
    assert len({r["value"] for r in one["trials"]}) == 3  # distinct fits, not one repeated
    assert _numbers(one) == _numbers(two)
    assert (tmp_path / "w1" / "trials.csv").read_text().count("\n") == 4
    # the waves draw exactly what a sequential optimize draws when it sees the same values
    sam = (
        optuna.samplers.RandomSampler(seed=0)
        if sampler == "random"
        else optuna.samplers.TPESampler(seed=0, n_startup_trials=2)
    )
    study = optuna.create_study(direction="minimize", sampler=sam)
    drawn = []

    def objective(trial):
        drawn.append(tune_mod.best_spec("dnn-regression", suggest(trial, "dnn-regression"), 2))
        return one["trials"][trial.number]["value"]

    study.optimize(objective, n_trials=3)
    assert drawn == [r["spec"] for r in one["trials"]]


_POOL_SCRIPT = """
import os, sys, time
from pathlib import Path
from assemblykit._resume import Journal
from assemblykit.sim.record import run_episodes

def episode(p):
    Path(p["dir"], f"{os.getpid()}.pid").touch()
    time.sleep(120)
    return p["seed"]

if __name__ == "__main__":
    # argv[2] == "journal": a journalled run (its workers leave SIGINT/SIGTERM to the parent)
    journal = (Journal(Path(sys.argv[1], "run"), key="k", total=4, what="episodes")
               if sys.argv[2] == "journal" else None)
    run_episodes(episode, [{"seed": s, "dir": sys.argv[1]} for s in range(4)], workers=2,
                 progress=False, journal=journal)
"""


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"  # a zombie has ended
    except FileNotFoundError:
        return False


def _start_two_workers(tmp_path, mode):
    """Run ``_POOL_SCRIPT`` (``mode`` "plain" or "journal": two pool workers, each touching
    ``PID.pid`` in ``tmp_path`` and sleeping) in a child Python; return the process once both
    workers run, and their pids."""
    import subprocess
    import sys
    import time

    script = tmp_path / "script.py"
    script.write_text(_POOL_SCRIPT)
    p = subprocess.Popen([sys.executable, str(script), str(tmp_path), mode], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE)  # fmt: skip
    t0 = time.monotonic()
    while len(list(tmp_path.glob("*.pid"))) < 2:
        assert p.poll() is None, p.communicate()
        assert time.monotonic() - t0 < 90, "the workers did not start"
        time.sleep(0.05)
    return p, [int(f.stem) for f in tmp_path.glob("*.pid")]


def _wait_until_ended(pids, message, timeout=10.0):
    import time

    t0 = time.monotonic()
    while any(_alive(pid) for pid in pids):
        assert time.monotonic() - t0 < timeout, message
        time.sleep(0.05)


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="needs /proc")
def test_workers_end_when_their_parent_is_killed(tmp_path):
    import signal

    p, pids = _start_two_workers(tmp_path, "plain")
    assert all(_alive(pid) for pid in pids)
    p.send_signal(signal.SIGKILL)
    # the orphaned workers held the parent's stdout/stderr: communicate returns once they end
    p.communicate(timeout=30)
    _wait_until_ended(pids, "orphaned workers still running")


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="needs /proc")
def test_a_second_signal_stops_a_pool_run_at_once_and_ends_its_workers(tmp_path):
    # The first SIGTERM lets the running episodes finish; the second must not wait for them
    # (they sleep for two minutes here): the parent ends with 143 and takes its workers along.
    import signal
    import subprocess
    import time

    p, pids = _start_two_workers(tmp_path, "journal")
    p.send_signal(signal.SIGTERM)
    time.sleep(1.0)
    assert p.poll() is None, "the first signal must wait for the running episodes"
    p.send_signal(signal.SIGTERM)
    try:
        _, err = p.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        p.kill()
        for pid in pids:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
        pytest.fail("the parent did not stop within 30 s of the second signal")
    assert p.returncode == 143, err.decode()
    assert "interrupted (SIGTERM): 0 of 4 episodes done" in err.decode()
    assert "Traceback" not in err.decode()
    _wait_until_ended(pids, "the workers outlived the stop")

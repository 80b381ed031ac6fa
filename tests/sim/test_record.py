import numpy as np
import pytest

from assemblykit.data import Dataset
from assemblykit.errors import ConfigError
from assemblykit.sim.record import run_episodes


def _episode(p):
    # seed comes from the params only: identical in any process
    rng = np.random.default_rng(p["seed"])
    return Dataset(
        X=rng.normal(size=(2, 1, 8)),
        y=np.array([p["seed"] % 2, 1]),
        class_names=("a", "b"),
        groups=np.array([p["seed"]] * 2),
    )


def _counting_episode(p):
    p["log"].write_text(p["log"].read_text() + f"{p['seed']}\n")
    return _episode(p)


class _Stop(Exception):
    pass


def _failing_episode(p):
    if p["seed"] == p["fail_at"]:
        raise _Stop
    return _episode(p)


def test_results_come_back_in_params_order_without_out():
    res = run_episodes(_episode, [{"seed": s} for s in (3, 1, 2)], progress=False)
    assert [int(r.groups[0]) for r in res] == [3, 1, 2]


def test_recording_appends_every_episode_in_order(tmp_path):
    out = tmp_path / "run.h5"
    run_episodes(_episode, [{"seed": s} for s in range(4)], out=out, progress=False)
    ds = Dataset.load(out)
    assert len(ds) == 8
    np.testing.assert_array_equal(ds.groups, np.repeat(np.arange(4), 2))
    np.testing.assert_allclose(ds.X[:2], _episode({"seed": 0}).X)


def test_interrupted_run_keeps_finished_episodes_and_resume_skips_them(tmp_path):
    out = tmp_path / "run.h5"
    params = [{"seed": s, "fail_at": 2} for s in range(5)]
    with pytest.raises(_Stop):
        run_episodes(_failing_episode, params, out=out, progress=False)
    partial = tmp_path / "run.h5.partial"
    assert partial.exists() and not out.exists()
    assert len(Dataset.load(partial)) == 4  # episodes 0 and 1

    log = tmp_path / "log.txt"
    log.write_text("")
    res = run_episodes(
        _counting_episode, [{"seed": s, "log": log} for s in range(5)], out=out, progress=False
    )
    assert log.read_text().split() == ["2", "3", "4"]
    assert res[0] is None and res[1] is None and res[2] is not None
    ds = Dataset.load(out)
    np.testing.assert_array_equal(ds.groups, np.repeat(np.arange(5), 2))
    # a finished file is resumed, not redone
    log.write_text("")
    run_episodes(
        _counting_episode, [{"seed": s, "log": log} for s in range(5)], out=out, progress=False
    )
    assert log.read_text() == ""
    assert len(Dataset.load(out)) == 10


def test_two_workers_give_the_same_file_as_one(tmp_path):
    params = [{"seed": s} for s in range(6)]
    run_episodes(_episode, params, out=tmp_path / "a.h5", workers=1, progress=False)
    run_episodes(_episode, params, out=tmp_path / "b.h5", workers=2, progress=False)
    a, b = Dataset.load(tmp_path / "a.h5"), Dataset.load(tmp_path / "b.h5")
    np.testing.assert_array_equal(a.X, b.X)
    np.testing.assert_array_equal(a.groups, b.groups)


def test_bad_arguments_are_rejected(tmp_path):
    with pytest.raises(ConfigError, match="keys"):
        run_episodes(_episode, [{"seed": 0}], keys=["a", "b"], progress=False)
    with pytest.raises(ConfigError, match="unique"):
        run_episodes(_episode, [{"seed": 0}] * 2, keys=["a", "a"], progress=False)
    with pytest.raises(ConfigError, match="workers"):
        run_episodes(_episode, [{"seed": 0}], workers=0, progress=False)


def _interrupted_episode(p):
    if p["seed"] == 1:
        raise KeyboardInterrupt
    return _episode(p)


def test_ctrl_c_keeps_the_partial_file_and_reraises(tmp_path):
    out = tmp_path / "run.h5"
    with pytest.raises(KeyboardInterrupt):
        run_episodes(_interrupted_episode, [{"seed": s} for s in range(3)], out=out, progress=False)
    assert len(Dataset.load(tmp_path / "run.h5.partial")) == 2

"""``tune``: seed 001's random search space, Optuna samplers, best config usable by bench."""

import csv
import json

import numpy as np
import pytest
import torch

from assemblykit.control.predictor import Predictor
from assemblykit.errors import ConfigError
from assemblykit.registry import parse_spec
from assemblykit.sim.peg import PegConfig, simulate_peg
from assemblykit.tasks.bench import make_estimator
from assemblykit.tasks.tune import TuneConfig, run_tune


@pytest.fixture(scope="module")
def peg_path(tmp_path_factory):
    torch.set_num_threads(1)
    out = tmp_path_factory.mktemp("tune") / "peg.h5"
    simulate_peg(
        PegConfig(grid_half_mm=8.0, grid_step_mm=4.0, descent_speed_mm_s=2.0, hold_ms=100.0),
        out, progress=False, verbose=False,
    )  # fmt: skip
    return str(out)


@pytest.mark.parametrize("sampler", ["random", "tpe"])
def test_tune_saves_trials_and_a_best_spec_that_bench_accepts(peg_path, tmp_path, sampler):
    cfg = TuneConfig(
        dataset=peg_path,
        model="dnn-regression",
        trials=3,
        epochs=2,
        sampler=sampler,
        device="cpu",
        per_episode=3,
    )
    doc = run_tune(cfg, progress=False, run_dir=tmp_path / "run")
    rows = list(csv.DictReader(open(tmp_path / "run" / "trials.csv")))
    assert len(rows) == 3
    for r in rows:  # seed 001 §4.3 space
        units = [int(u) for u in r["hidden_units"].split("-")]
        assert 1 <= len(units) <= 5 and all(32 <= u <= 512 for u in units)
        assert r["activation"] in ("relu", "sigmoid", "tanh") and 1e-4 <= float(r["lr"]) <= 1e-2
    best = json.loads((tmp_path / "run" / "best.json").read_text())
    assert best["value"] == pytest.approx(min(float(r["value"]) for r in rows))
    name, params = parse_spec(best["spec"])
    assert name == "dnn-regression" and params["max_epochs"] == 2
    rng = np.random.default_rng(0)
    make_estimator(best["spec"], seed=0).fit(rng.random((8, 20, 10)), rng.random((8, 2)))
    assert (tmp_path / "run" / "best.toml").is_file()
    # the run directory is a predictor that `assemble peg --model` takes
    pred = Predictor.load(tmp_path / "run")
    assert pred.kind == "regressor" and pred.window == 10
    assert "mae_mm" in doc["best"]["test"]


def test_tune_rejects_unknown_sampler_and_model(peg_path):
    with pytest.raises(ConfigError, match="sampler"):
        TuneConfig(dataset=peg_path, sampler="grid")
    with pytest.raises(ConfigError, match="model"):
        TuneConfig(dataset=peg_path, model="knn-dtw")

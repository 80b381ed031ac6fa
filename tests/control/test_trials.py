"""Trials: Wilson intervals, the peg trial run and its report, the BtB mating loop, CLI."""

import json
from types import SimpleNamespace

import pytest
from typer.testing import CliRunner

from assemblykit.control._cli import app
from assemblykit.control.trials import wilson_interval


def test_wilson_interval_matches_published_values():
    # Wilson score intervals at 95 % (e.g. Newcombe 1998, Table I)
    assert wilson_interval(0, 10) == pytest.approx([0.0, 0.2775], abs=1e-4)
    assert wilson_interval(5, 10) == pytest.approx([0.2366, 0.7634], abs=1e-4)
    assert wilson_interval(10, 10) == pytest.approx([0.7225, 1.0], abs=1e-4)
    assert wilson_interval(0, 0) is None


def test_assemble_peg_cli_runs_baselines_and_writes_the_report(tmp_path):
    res = CliRunner().invoke(
        app,
        ["peg", "--trials", "2", "--strategy", "spiral", "--strategy", "straight-descent",
         "--error-mm", "1.5", "--time-limit", "6", "--json", "--out", str(tmp_path)],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    doc = json.loads(res.output)
    for key in (
        "success_rate",
        "success_rate_ci95",
        "median_seconds",
        "peak_force_max",
        "safety_violations",
    ):
        assert set(doc[key]) == {"spiral", "straight-descent"}
    assert doc["ci_method"].startswith("Wilson")
    assert doc["strategies"]["spiral"]["success_rate"] == 1.0  # ±1.5 mm: the spiral finds it
    assert all(v < 40.0 for v in doc["peak_force_max"].values())
    run = tmp_path / "assemble-peg"
    run = next(run.iterdir())
    for name in ("metrics.json", "results.csv", "config.toml", "report.md", "success_vs_time.png",
                 "peak_force.png", "example_forces.png", "example_paths.png"):  # fmt: skip
        assert (run / name).is_file(), name
    # rendered offscreen (EGL: CPU rendering works on the machines this project targets)
    from PIL import Image

    assert Image.open(run / "trial0.gif").n_frames > 5


def test_learned_strategy_without_model_is_a_clear_error(tmp_path):
    res = CliRunner().invoke(
        app, ["peg", "--trials", "1", "--strategy", "search-and-hop", "--out", str(tmp_path)]
    )
    assert res.exit_code == 2 and "need a model" in res.output


class _Outside:
    """A region 'classifier' that always says the plug is outside the tolerance."""

    def predict_window(self, x):
        return SimpleNamespace(label="outside")


def test_assemble_btb_runs_the_strategies_on_the_twin_through_the_safety_layer(monkeypatch):
    from assemblykit.control import trials
    from assemblykit.sim.btb import BtbConfig

    monkeypatch.setattr(trials, "_predictor", lambda model, backend: _Outside())
    cfg = BtbConfig()
    half_x = cfg.tolerance_x_mm / 2
    params = {"scene": cfg.to_dict(), "model": "unused", "trial": 0, "seed": 0,
              "max_force_n": 40.0, "start_mm": [-1.4 * half_x, 0.0]}  # fmt: skip
    mating, blind = trials._btb_trial(params)
    # outside in -x: blind mating fails; the loop's candidates (axes first) find the mate
    assert blind["strategy"] == "btb-blind" and not blind["success"] and blind["pushes"] == 1
    assert mating["strategy"] == "btb-mating" and mating["success"], mating["status"]
    assert 2 <= mating["pushes"] <= 5 and mating["predicted"][0] == "outside"
    assert abs(mating["final_offset_mm"][0]) <= half_x
    for row in (mating, blind):  # the truth stays under the limit; no stop was needed
        assert row["peak_force"] < 40.0 and sum(row["safety_counts"].values()) == 0
    params["start_mm"] = [0.0, 0.0]  # aligned: both mate with one push
    mating, blind = trials._btb_trial(params)
    assert mating["success"] and blind["success"] and mating["pushes"] == blind["pushes"] == 1

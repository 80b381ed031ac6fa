"""Trials: Wilson intervals, the peg trial run and its report, the BtB mating loop, CLI."""

import json
from types import SimpleNamespace

import numpy as np
import pytest
from typer.testing import CliRunner

from assemblykit.control._cli import app
from assemblykit.control.trials import btb_mating, wilson_interval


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


class _Pusher:
    """A BtB pusher that mates within the tolerance rectangle."""

    def __init__(self, start):
        self.config = SimpleNamespace(tolerance_x_mm=0.18, tolerance_y_mm=0.23)
        self.offset_mm = np.asarray(start, dtype=float)
        self.pushes, self.sim_seconds = 0, 0.0

    def move_relative(self, d):
        self.offset_mm = self.offset_mm + np.asarray(d)[:2]

    def push(self):
        self.pushes += 1
        self.sim_seconds += 0.14
        inside = abs(self.offset_mm[0]) <= 0.09 and abs(self.offset_mm[1]) <= 0.115
        return SimpleNamespace(mated=inside, peak_force=35.0, series=np.zeros(50))


class _Outside:
    def predict_window(self, x):
        return SimpleNamespace(label="outside")


def test_btb_loop_corrects_an_offset_outside_the_tolerance():
    p = _Pusher((-0.13, 0.0))  # outside in -x: the +x correction (2nd candidate) mates
    out = btb_mating(p, _Outside())
    assert out["success"] and out["pushes"] == 3 and out["safety_violations"] == 0
    assert abs(p.offset_mm[0]) <= 0.09


def test_btb_loop_stops_on_a_push_above_the_force_limit():
    p = _Pusher((0.2, 0.2))
    p.push = lambda: SimpleNamespace(mated=False, peak_force=45.0, series=np.zeros(50))
    out = btb_mating(p, _Outside(), max_force_n=40.0)
    assert not out["success"] and out["safety_violations"] == 1
    assert out["safety_events"][0]["value"] == 45.0

"""Per-cycle latency of the predict-and-command step against the 20 ms control cycle.

Runs the learned search (``search-and-insert``, a prediction every cycle) on the peg twin
and times, per cycle, what happens between reading the observation and handing the command
to the safety layer: channel selection, the model's forward pass, the strategy's decision
and the safety checks of the command (the physics step is not counted: on a real robot
that is wall time the controller waits anyway).

Usage::

    python benchmarks/control_latency.py --model RUN_DIR [--trials 3] [--threads 1]

Without ``--model`` a DNN regressor is trained in a few seconds on a small collection so
the benchmark is self-contained. Prints p50 / p99 / max [ms] and the ratio p99 / 20 ms.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np


def _quick_model(tmp: str) -> str:
    from assemblykit.sim.peg import PegConfig, simulate_peg
    from assemblykit.tasks.peg import train_predictor

    ds = simulate_peg(
        PegConfig(grid_half_mm=8.0, grid_step_mm=4.0, descent_speed_mm_s=2.0, hold_ms=200.0),
        progress=False, verbose=False,
    )  # fmt: skip
    spec = "dnn-regression:hidden_units=128-96-128,max_epochs=5"
    train_predictor(ds, spec, tmp, inputs="all", device="cpu")
    return tmp


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", help="predictor directory; default: train a small one")
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(args.threads)
    from assemblykit.control import Predictor, SearchAndInsert
    from assemblykit.control._loop import run_strategy
    from assemblykit.control.twin_robot import PegTwinRobot
    from assemblykit.sim.peg import PegConfig

    with tempfile.TemporaryDirectory() as tmp:
        path = args.model or _quick_model(tmp)
        pred = Predictor.load(path)
        scene = PegConfig.from_dict(pred.info.get("dataset_config") or {})
        lat: list[float] = []
        rng = np.random.default_rng(0)
        t0 = time.perf_counter()
        for i in range(args.trials):
            robot = PegTwinRobot(
                scene, episode=2_000_000 + i, start_mm=tuple(rng.uniform(-15, 15, 2)), max_seconds=7
            )
            res = run_strategy(robot, SearchAndInsert(pred, search_force_n=20.0), time_limit_s=5.0)
            lat += res.latency_s
        wall = time.perf_counter() - t0
    ms = np.array(lat) * 1e3
    p50, p99 = np.percentile(ms, [50, 99])
    print(
        f"model: {pred.info.get('spec')} on {len(pred.channels)} channels x {pred.window} samples"
    )
    print(f"cycles timed: {len(ms)} over {args.trials} trials ({wall:.1f} s wall incl. physics)")
    print(f"predict-and-command latency: p50 {p50:.3f} ms, p99 {p99:.3f} ms, max {ms.max():.3f} ms")
    print(
        f"p99 / 20 ms cycle = {p99 / 20.0:.3f} ({'fits' if p99 < 20.0 else 'does NOT fit'} the cycle)"
    )


if __name__ == "__main__":
    main()

"""Per-cycle latency of the predict-and-command step against the 20 ms control cycle.

Runs the learned search (``search-and-insert``, a prediction every cycle) on the peg twin
and times, per cycle, what happens between reading the observation and handing the command
to the safety layer: channel selection, the model's forward pass, the strategy's decision
and the safety checks of the command (the physics step is not counted: on a real robot
that is wall time the controller waits anyway).

Usage::

    python benchmarks/control_latency.py --model RUN_DIR [--trials 3] [--threads 1]
    python benchmarks/control_latency.py --spec cnn1d --backend both --threads 1 2 \\
        --cycles 1000 --json out.json
    python benchmarks/control_latency.py --dsnn --backend both --threads 1 2

Without ``--model`` a model of ``--spec`` (default a DNN regressor) is trained in a few
seconds on a small collection so the benchmark is self-contained. ``--backend onnx``/``both``
exports it (``model/model.onnx``) and times ONNX Runtime too; ``--threads`` lists the thread
counts to time (torch threads and ONNX Runtime intra-op threads alike). Trials run until
``--cycles`` cycles (and ``--trials`` trials) are timed; the first ``--warmup`` cycles of a
setting are not counted. Prints p50 / p99 / max [ms] against ``--target-ms`` (default 1 ms:
the force/torque target; the 20 ms cycle is printed as well), and the same statistics of
parts of the step (:func:`time_strategy`): the predictor call alone, the step's CPU time
(on a loaded machine the wall-clock tail is mostly other processes' turns: compare the two)
and the step without the twin robot's inverse kinematics (the arm's own controller does
that on real hardware).

``--dsnn`` times the seed-003 Siamese aligner's ``predict_step`` (the DSNN ``cpu`` config on
two 96 px cameras, weights from a one-epoch fit on random images: latency does not depend
on them) against seed 003's 43 ms response time (measured there on a GPU).

``--hvdssn cpu [paper]`` times seed 002's HV-DSSN causal step (``predict_step``: the 18
channels of the current observation with the reference, the previous prediction as the
gating context; the reference features are cached while the reference images stay the same,
as in the servo) against seed 002's 8 ms control cycle (125 Hz). Weights come from a
one-epoch fit on random images (2 samples for the paper config; latency does not depend on
them). The paper config (ConvNeXt-B + SE-ResNet-50, 256 px, 158 M parameters) is timed with
torch only and over ``--dsnn-budget-s`` at most: on a CPU it takes seconds per step.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

import numpy as np

CYCLE_MS = 20.0
DSNN_TARGET_MS = 43.0
HVDSSN_TARGET_MS = 8.0


def _quick_model(tmp: str, spec: str) -> str:
    from assemblykit.sim.peg import PegConfig, simulate_peg
    from assemblykit.tasks.peg import train_predictor

    ds = simulate_peg(
        PegConfig(grid_half_mm=8.0, grid_step_mm=4.0, descent_speed_mm_s=2.0, hold_ms=200.0),
        progress=False, verbose=False,
    )  # fmt: skip
    train_predictor(ds, spec, tmp, inputs="all", device="cpu")
    return tmp


def _stats(ms: np.ndarray, target_ms: float) -> dict:
    p50, p99 = np.percentile(ms, [50, 99])
    return {
        "cycles": int(ms.size),
        "p50_ms": float(p50),
        "p99_ms": float(p99),
        "max_ms": float(ms.max()),
        "target_ms": target_ms,
        "met": bool(p99 <= target_ms),
    }


def _set_threads(threads: int) -> None:
    import torch

    torch.set_num_threads(threads)


class _TimedPredictor:
    """``pred`` with the duration of each call recorded (the model's share of a cycle)."""

    def __init__(self, pred):
        self._pred = pred
        self.calls: list[float] = []

    def __getattr__(self, name):
        return getattr(self._pred, name)

    def __call__(self, history, channel_names):
        t0 = time.perf_counter()
        out = self._pred(history, channel_names)
        self.calls.append(time.perf_counter() - t0)
        return out


def time_strategy(
    pred, *, cycles: int, trials: int, warmup: int, seed: int = 0
) -> dict[str, np.ndarray]:
    """Per-cycle figures [ms] of search-and-insert on the peg twin with predictor ``pred``.

    Returns a dict of arrays, one value per timed cycle (after ``warmup``):

    - ``wall``: the predict-and-command step as the loop times it (``latency_s``):
      ``select_action`` (channel selection, model, decision) and the safety layer's
      ``move_relative``, which hands the command on to the robot;
    - ``cpu``: the CPU time of this process in that step (``time.process_time``; with one
      thread the work of the step itself, so ``wall`` - ``cpu`` is time the OS gave to other
      processes, which a loaded machine adds to the tail);
    - ``robot``: the wall time inside the twin robot's own ``move_relative`` within the
      step: its inverse kinematics, the work a real arm's Cartesian controller does;
    - ``controller``: ``wall`` - ``robot``, what runs on the controller's side;
    - ``predict``: the predictor calls (one per cycle that predicts).
    """
    from assemblykit.control import SearchAndInsert
    from assemblykit.control._loop import run_strategy
    from assemblykit.control.safety import SafeRobot
    from assemblykit.control.twin_robot import PegTwinRobot
    from assemblykit.sim.peg import PegConfig

    scene = PegConfig.from_dict(pred.info.get("dataset_config") or {})
    lat: list[float] = []
    cpu: list[float] = []
    robot_s: list[float] = []
    cur = {"cpu0": 0.0, "robot": 0.0}
    timed = _TimedPredictor(pred)
    rng = np.random.default_rng(seed)
    i = 0
    while len(lat) < cycles + warmup or i < trials:
        robot = PegTwinRobot(
            scene, episode=2_000_000 + i, start_mm=tuple(rng.uniform(-15, 15, 2)), max_seconds=7
        )
        twin_move = robot.move_relative

        def robot_move(delta, twin_move=twin_move):
            t0 = time.perf_counter()
            try:
                return twin_move(delta)
            finally:
                cur["robot"] += time.perf_counter() - t0

        robot.move_relative = robot_move
        safe = SafeRobot(robot)
        safe_move = safe.move_relative

        def checked_move(delta, safe_move=safe_move):
            safe_move(delta)  # raises SafetyError: the loop then records no latency either
            cpu.append(time.process_time() - cur["cpu0"])
            robot_s.append(cur["robot"])

        safe.move_relative = checked_move
        strategy = SearchAndInsert(timed, search_force_n=20.0)
        select = strategy.select_action

        def timed_select(obs, select=select):
            cur["cpu0"], cur["robot"] = time.process_time(), 0.0
            return select(obs)

        strategy.select_action = timed_select
        res = run_strategy(safe, strategy, time_limit_s=5.0)
        lat += res.latency_s
        i += 1
    wall = np.array(lat[warmup:]) * 1e3
    robot_ms = np.array(robot_s[warmup:]) * 1e3
    return {
        "wall": wall,
        "cpu": np.array(cpu[warmup:]) * 1e3,
        "robot": robot_ms,
        "controller": wall - robot_ms,
        "predict": np.array(timed.calls[warmup:]) * 1e3,
    }


def bench_predictor(args) -> dict:
    from assemblykit.control._onnx import load_predictor
    from assemblykit.models._export import export_run_dir

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        path = args.model or _quick_model(tmp, args.spec)
        backends = ["torch", "onnx"] if args.backend == "both" else [args.backend]
        if "onnx" in backends:
            export_run_dir(path)
        spec = None
        for backend in backends:
            for threads in args.threads:
                _set_threads(threads)
                kw = {"intra_op_threads": threads} if backend == "onnx" else {}
                pred = load_predictor(path, backend=backend, **kw)
                spec = pred.info.get("spec")
                t0 = time.perf_counter()
                ms = time_strategy(pred, cycles=args.cycles, trials=args.trials, warmup=args.warmup)
                row = {"backend": backend, "threads": threads, **_stats(ms["wall"], args.target_ms)}
                for part in ("predict", "cpu", "controller", "robot"):
                    row[part] = _stats(ms[part], args.target_ms)
                row["wall_s"] = time.perf_counter() - t0
                rows.append(row)
                _print_row(row, f"{spec} [{len(pred.channels)} x {pred.window}]")
    return {"model": spec, "kind": "strategy", "rows": rows}


def bench_dsnn(args) -> dict:
    from assemblykit.models._export import OnnxModel, export_onnx
    from assemblykit.registry import MODELS

    _set_threads(max(args.threads))
    rng = np.random.default_rng(0)
    X = rng.integers(0, 256, (8, 12, 96, 96), dtype=np.uint8)
    y = rng.standard_normal((8, 2)).astype(np.float32)
    est = MODELS.create(
        "dsnn", config="cpu", max_epochs=1, pretrain_epochs=0, batch_size=4, device="cpu",
        random_state=0,
    ).fit(X, y)  # fmt: skip
    ref, dev = X[0, :6], X[0, 6:]
    n = max(args.dsnn_repeats, 1)
    budget = args.dsnn_budget_s
    backends = ["torch", "onnx"] if args.backend == "both" else [args.backend]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        onnx_file = export_onnx(est, os.path.join(tmp, "dsnn.onnx"), example=X[:4]) if (
            "onnx" in backends
        ) else None  # fmt: skip
        for backend in backends:
            for threads in args.threads:
                _set_threads(threads)
                if backend == "torch":
                    ms = _time_calls(lambda: est.predict_step(ref, dev), n, budget_s=budget)
                else:
                    model = OnnxModel(onnx_file, intra_op_threads=threads)
                    ms = _time_calls(lambda m=model: m.predict_step(ref, dev), n, budget_s=budget)
                row = {"backend": backend, "threads": threads, **_stats(ms, DSNN_TARGET_MS)}
                rows.append(row)
                _print_row(row, "dsnn cpu config predict_step (2 cameras, 96 px)")
    return {"model": "dsnn:config=cpu", "kind": "predict_step", "rows": rows}


def bench_hvdssn(args) -> dict:
    from assemblykit.models._hvdssn import CONFIGS, HVDSSNOnnxStep, export_step_onnx
    from assemblykit.registry import MODELS

    rows = []
    backends = ["torch", "onnx"] if args.backend == "both" else [args.backend]
    for config in args.hvdssn:
        _set_threads(max(args.threads))
        size = CONFIGS[config].image_size
        n_fit = 2 if config == "paper" else 8
        rng = np.random.default_rng(0)
        X = rng.integers(0, 256, (n_fit, 18, size, size), dtype=np.uint8)
        y = rng.standard_normal((n_fit, 6)).astype(np.float32)
        est = MODELS.create(
            "hvdssn", config=config, max_epochs=1, batch_size=2, device="cpu", random_state=0,
        ).fit(X, y, sequence_ids=np.zeros(n_fit, np.int64))  # fmt: skip
        obs = X[0]
        n = max(args.dsnn_repeats, 1)
        what = f"hvdssn {config} config predict_step (18 x {size} x {size})"
        with tempfile.TemporaryDirectory() as tmp:
            for backend in backends if config != "paper" else ["torch"]:
                for threads in args.threads:
                    _set_threads(threads)
                    if backend == "torch":
                        state = [None]

                        def call(state=state, est=est, obs=obs):
                            _, state[0] = est.predict_step(obs, state[0])

                    else:
                        path = export_step_onnx(
                            est, os.path.join(tmp, f"{config}.onnx"), example=X[:2]
                        )
                        model = HVDSSNOnnxStep(path, intra_op_threads=threads)
                        state = [None]

                        def call(state=state, model=model, obs=obs):
                            _, state[0] = model.predict_step(obs, state[0])

                    ms = _time_calls(call, n, warmup=3, budget_s=args.dsnn_budget_s)
                    row = {
                        "backend": backend, "threads": threads, "config": config,
                        "n_parameters": est.n_parameters(), **_stats(ms, HVDSSN_TARGET_MS),
                    }  # fmt: skip
                    rows.append(row)
                    _print_row(row, what)
    return {"model": "hvdssn", "kind": "predict_step", "rows": rows}


def _time_calls(fn, n: int, warmup: int = 5, budget_s: float = np.inf) -> np.ndarray:
    """``n`` timed calls [ms] after ``warmup``; fewer (at least 20) if ``budget_s`` runs out."""
    for _ in range(warmup):
        fn()
    out = []
    start = time.perf_counter()
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        out.append((time.perf_counter() - t0) * 1e3)
        if len(out) >= min(20, n) and time.perf_counter() - start > budget_s:
            break
    return np.array(out)


_PARTS = {
    "predict": "predictor call alone",
    "cpu": "CPU time of the step",
    "controller": "step without the twin's IK",
    "robot": "twin's IK (robot side)",
}


def _print_row(row: dict, what: str) -> None:
    for part, label in _PARTS.items():
        if part not in row:
            continue
        p = row[part]
        print(
            f"{what} {row['backend']:>5} {row['threads']} thread(s), {label}: "
            f"{p['cycles']} values, p50 {p['p50_ms']:.3f} ms, p99 {p['p99_ms']:.3f} ms, "
            f"max {p['max_ms']:.3f} ms",
            flush=True,
        )
    print(
        f"{what} {row['backend']:>5} {row['threads']} thread(s): {row['cycles']} cycles, "
        f"p50 {row['p50_ms']:.3f} ms, p99 {row['p99_ms']:.3f} ms, max {row['max_ms']:.3f} ms; "
        f"target p99 <= {row['target_ms']:g} ms: {'met' if row['met'] else 'NOT met'}; "
        f"p99 / {CYCLE_MS:g} ms cycle = {row['p99_ms'] / CYCLE_MS:.3f}",
        flush=True,
    )


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", help="predictor directory; default: train a small one")
    ap.add_argument("--spec", default="dnn-regression:hidden_units=128-96-128,max_epochs=5")
    ap.add_argument("--trials", type=int, default=3, help="trials at least")
    ap.add_argument("--cycles", type=int, default=0, help="timed cycles at least")
    ap.add_argument("--warmup", type=int, default=20, help="untimed first cycles per setting")
    ap.add_argument("--threads", type=int, nargs="+", default=[1], help="thread counts to time")
    ap.add_argument("--backend", choices=["torch", "onnx", "both"], default="torch")
    ap.add_argument("--target-ms", type=float, default=1.0, help="p99 target [ms]")
    ap.add_argument("--dsnn", action="store_true", help="time the DSNN cpu config instead")
    ap.add_argument("--dsnn-repeats", type=int, default=1000)
    ap.add_argument("--dsnn-budget-s", type=float, default=float("inf"), help="per setting")
    ap.add_argument(
        "--hvdssn", nargs="+", choices=["cpu", "paper", "tiny"], help="time HV-DSSN configs instead"
    )
    ap.add_argument("--json", help="write the measurements here")
    args = ap.parse_args(argv)
    if args.hvdssn:
        res = bench_hvdssn(args)
    else:
        res = bench_dsnn(args) if args.dsnn else bench_predictor(args)
    res["cpus"] = os.cpu_count()
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(res, f, indent=2)
    return res


if __name__ == "__main__":
    main()

"""ONNX Runtime vs torch in the closed loop: paired ``assemble peg`` trials and McNemar's test.

Runs ``assemble peg`` (:func:`assemblykit.control.trials.run_peg_trials`, the command's own
code) twice on the same seed, so both runs see the same start states and the same
randomisation draw: once with ``--predictor torch`` and once with ``--predictor onnx``.
Per strategy it prints the successes of each, how many of the paired trials have the same
outcome, how many are identical to the control cycle (same status, cycles, seconds, final
error and peak force), and the exact McNemar test on the discordant pairs: with ``b`` trials
that only torch inserts and ``c`` that only ONNX inserts, ``p = binomtest(b, b + c, 0.5)``
(two-sided; 1 when there is no discordant pair). A small ``p`` says the two backends differ
in success rate; a large one says the data show no difference.

Why not equal rates: the two backends agree to about 1e-7 relative (the parity record of the
export), but contact makes the trajectories chaotic. A prediction that differs in the 7th
digit moves the peg by a few nanometres, the next contact then differs, and after a few
seconds of sliding two runs can end on either side of the time limit. The model-free
strategies (``spiral``, ``straight-descent``) never call the predictor: their rows must be
identical trial for trial, which checks that the pairing holds.

    python benchmarks/onnx_vs_torch.py --model RUN_DIR --trials 60 --seed 11 \\
        --strategy search-and-hop --strategy spiral
    python benchmarks/onnx_vs_torch.py --trials 20 --json out.json   # trains a quick model

``--model`` is a predictor directory (from ``tune`` or ``train_predictor``). Its ONNX export
is used if one made from its weights is present; otherwise the directory is copied to a
temporary folder and exported there (the given directory is not written to). Without
``--model`` a joint-torque DNN regressor is trained on ``simulate peg`` (seed 001's 121
positions; quick training, a few minutes on one core). Every process uses one BLAS thread.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

BACKENDS = ("torch", "onnx")
#: Columns that must be equal for two paired trials to count as identical.
SAME_KEYS = ("status", "steps", "seconds", "final_error_mm", "peak_force")


def _trained_model(tmp: Path) -> Path:
    from assemblykit.data import load_dataset
    from assemblykit.sim.peg import PegConfig, simulate_peg
    from assemblykit.tasks.peg import train_predictor

    data = tmp / "peg.h5"
    simulate_peg(PegConfig(), data, progress=False, verbose=False)
    out = tmp / "predictor"
    train_predictor(load_dataset(data), "dnn-regression", out, inputs="joint_torques",
                    quick=True, seed=0, device="cpu")  # fmt: skip
    return out


def _exported(model: Path, tmp: Path) -> tuple[Path, dict]:
    """A predictor directory with a fresh ONNX export of ``model``; the export's record."""
    from assemblykit.control._onnx import _fresh_onnx
    from assemblykit.models._export import export_run_dir, info_path

    if _fresh_onnx(model) is None:
        copy = tmp / "exported"
        shutil.copytree(model, copy)
        export_run_dir(copy)
        model = copy
    path = _fresh_onnx(model)
    return model, json.loads(info_path(path).read_text(encoding="utf-8"))


def _rows(run_dir: Path) -> dict[tuple[str, int], dict]:
    with open(run_dir / "results.csv", newline="", encoding="utf-8") as f:
        return {(r["strategy"], int(r["trial"])): r for r in csv.DictReader(f)}


def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact McNemar p-value for ``b`` and ``c`` discordant pairs."""
    from scipy.stats import binomtest

    return 1.0 if b + c == 0 else float(binomtest(b, b + c, 0.5).pvalue)


def _final_diff(a: dict, b: dict) -> float:
    """Largest per-axis difference [mm] of two trials' final errors."""
    ea, eb = (np.asarray(json.loads(r["final_error_mm"]), dtype=float) for r in (a, b))
    return float(np.max(np.abs(ea - eb)))


def compare(rows: dict[str, dict], strategies: list[str], trials: int) -> dict:
    """Per strategy: successes of each backend, agreement, identity and McNemar's p."""
    from assemblykit.registry import STRATEGIES

    out = {}
    for s in strategies:
        pairs = [(rows["torch"][(s, i)], rows["onnx"][(s, i)]) for i in range(trials)]
        ok = [(a["success"] == "True", b["success"] == "True") for a, b in pairs]
        b = sum(t and not o for t, o in ok)
        c = sum(o and not t for t, o in ok)
        out[s] = {
            "learned": bool(STRATEGIES.get(s).tags.get("learned")),
            "trials": trials,
            "successes": {"torch": sum(t for t, _ in ok), "onnx": sum(o for _, o in ok)},
            "same_outcome": sum(t == o for t, o in ok),
            "same_cycles": sum(
                a["status"] == o["status"] and a["steps"] == o["steps"] for a, o in pairs
            ),  # fmt: skip
            "identical": sum(all(a[k] == o[k] for k in SAME_KEYS) for a, o in pairs),
            "max_final_error_diff_mm": max(_final_diff(a, o) for a, o in pairs),
            "only_torch": b,
            "only_onnx": c,
            "mcnemar_p": mcnemar_exact(b, c),
            "pairs": [
                {
                    name: {k: p[j][k] for k in ("status", "steps", "seconds")}
                    for j, name in enumerate(BACKENDS)
                }
                for p in pairs
            ],  # fmt: skip
            "flips": [
                {
                    "trial": i,
                    **{
                        f"{k}_{name}": p[j][k]
                        for j, name in enumerate(BACKENDS)
                        for k in ("status", "seconds")
                    },
                }  # fmt: skip
                for i, p in enumerate(pairs)
                if ok[i][0] != ok[i][1]
            ],
        }
    return out


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", help="predictor directory; default: train a quick one")
    ap.add_argument("--trials", type=int, default=60)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--strategy", action="append", help="repeatable; default search-and-hop")
    ap.add_argument("--time-limit", type=float, default=15.0)
    ap.add_argument("--workers", default="1", help="as assemble peg --workers (default 1)")
    ap.add_argument("--json", help="write the figures here")
    args = ap.parse_args(argv)
    if args.trials < 1:
        ap.error("--trials must be >= 1")
    from assemblykit.control.trials import PegTrialConfig, run_peg_trials
    from assemblykit.sim.record import resolve_workers

    strategies = args.strategy or ["search-and-hop"]
    t_start = time.perf_counter()
    load_start = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="assemblykit-onnx-vs-torch-") as t:
        tmp = Path(t)
        model = Path(args.model) if args.model else _trained_model(tmp)
        model, export = _exported(model, tmp)
        spec = json.loads((model / "predictor.json").read_text(encoding="utf-8"))["info"]
        rows, wall, rates = {}, {}, {}
        for backend in BACKENDS:
            cfg = PegTrialConfig(
                model=str(model), trials=args.trials, seed=args.seed, strategies=strategies,
                time_limit_s=args.time_limit, workers=resolve_workers(args.workers),
                out=str(tmp / backend), gif=False, predictor=backend,
            )  # fmt: skip
            t0 = time.perf_counter()
            doc = run_peg_trials(cfg, progress=False, run_dir=tmp / backend / "run")
            wall[backend] = time.perf_counter() - t0
            rows[backend] = _rows(Path(doc["run_dir"]))
            rates[backend] = {k: v["success_rate"] for k, v in doc["strategies"].items()}
    res = {
        "model": str(args.model or "quick joint-torque DNN regressor (trained here)"),
        "spec": spec.get("spec"),
        "trials": args.trials,
        "seed": args.seed,
        "time_limit_s": args.time_limit,
        "export_parity": export.get("parity"),
        "strategies": compare(rows, strategies, args.trials),
        "success_rate": rates,
        "wall_s": wall,
        "load_average": {"start": load_start, "end": os.getloadavg()[0]},
        "seconds": time.perf_counter() - t_start,
    }
    par = res["export_parity"] or {}
    print(f"assemble peg, {args.trials} paired trials (seed {args.seed}), torch vs ONNX Runtime; "
          f"export parity {par.get('metric', '?')} {par.get('error', float('nan')):.2g}")  # fmt: skip
    print(f"{'strategy':<20} {'torch':>7} {'onnx':>7} {'same':>6} {'cycles':>6} "
          f"{'identical':>9} {'b/c':>6} {'McNemar p':>10}")  # fmt: skip
    for s, v in res["strategies"].items():
        n = v["trials"]
        print(f"{s:<20} {v['successes']['torch']:>3}/{n:<3} {v['successes']['onnx']:>3}/{n:<3} "
              f"{v['same_outcome']:>6} {v['same_cycles']:>6} {v['identical']:>9} "
              f"{str(v['only_torch']) + '/' + str(v['only_onnx']):>6} {v['mcnemar_p']:>10.3g}")  # fmt: skip
        print(f"  largest final-error difference of a pair: {v['max_final_error_diff_mm']:.3g} mm")
        for f in v["flips"]:
            print(f"  trial {f['trial']}: torch {f['status_torch']} at {float(f['seconds_torch']):.2f} s, "
                  f"onnx {f['status_onnx']} at {float(f['seconds_onnx']):.2f} s")  # fmt: skip
    print("same: same success; cycles: same status and control cycles; identical: also the "
          "same seconds, final error and peak force to the last digit; b/c: trials only torch "
          "/ only ONNX inserts")  # fmt: skip
    print(f"wall: torch {wall['torch']:.0f} s, onnx {wall['onnx']:.0f} s; load average "
          f"{load_start:.1f} -> {res['load_average']['end']:.1f}")  # fmt: skip
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2), encoding="utf-8")
    for s in strategies:
        v = res["strategies"][s]
        if not v["learned"] and v["identical"] != v["trials"]:
            print(f"{s} never calls the predictor, yet its paired trials differ: the pairing "
                  "is broken", file=sys.stderr)  # fmt: skip
            sys.exit(1)
    return res


if __name__ == "__main__":
    main()

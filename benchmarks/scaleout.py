"""Scale-out: ``simulate peg`` and ``assemble peg`` with 1 and 2 worker processes.

Times each CLI command end to end (a fresh interpreter, the workers' start-up included)
with ``--workers 1`` and ``--workers N`` in the same run, checks that the outputs are
identical (the datasets array for array; the per-trial CSV row for row, wall-clock columns
apart), and prints the wall seconds, the CPU seconds (the command and its workers) and the
speed-up. The machine's load average is printed at the start and the end: on a shared
machine wall time includes other processes' turns, and with no idle core there is nothing
for a second worker to use.

- ``simulate peg``: seed 001's dataset, the default config (121 positions 4 mm apart, 0.5
  mm/s descent, 2000 ms hold; ~0.25 CPU s per episode: ~30 CPU s, so the workers' start-up,
  a few CPU s each, does not decide the ratio as it does for ``--quick``).
- ``assemble peg``: a joint-torque DNN regressor trained on that dataset (quick training,
  not timed), ``--trials`` start states (default 40; each worker first spends ~7 CPU s
  importing torch and MuJoCo and loading the predictor, so 20 trials show mostly that) run
  by search-and-insert and straight-descent, 6 s limit per trial.

Every run uses one BLAS/OpenMP thread per process (``OMP_NUM_THREADS=1``), so a worker
count is a core count.

    python benchmarks/scaleout.py                     # ~2-3 min on an idle 2-core machine
    python benchmarks/scaleout.py --workers 4 --json scaleout.json
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
CLI = [sys.executable, "-c", "from assemblykit.cli import app; app()"]
ENV = {
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "MPLBACKEND": "Agg",
    "PYTHONWARNINGS": "ignore",
}
STRATEGIES = ("search-and-insert", "straight-descent")


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _run(args: list[str]) -> tuple[str, float, float]:
    """Run the CLI with ``args``; (stdout, wall s, CPU s of it and its workers)."""
    t0, c0 = time.perf_counter(), _children_cpu()
    done = subprocess.run([*CLI, *args], capture_output=True, text=True, cwd=ROOT,
                          env={**os.environ, **ENV}, timeout=1200)  # fmt: skip
    wall, cpu = time.perf_counter() - t0, _children_cpu() - c0
    if done.returncode != 0:
        tail = " | ".join((done.stderr or done.stdout).strip().splitlines()[-4:])
        raise RuntimeError(f"assemblykit {' '.join(args[:2])} failed ({done.returncode}): {tail}")
    return done.stdout, wall, cpu


def _same_peg(a: Path, b: Path) -> bool:
    from assemblykit.data import Dataset
    from assemblykit.sim.peg import traces_path

    for pa, pb in ((a, b), (traces_path(a), traces_path(b))):
        da, db = Dataset.load(pa), Dataset.load(pb)
        for name in ("X", "y", "targets", "groups", "lengths"):
            va, vb = getattr(da, name), getattr(db, name)
            if (va is None) != (vb is None) or (va is not None and not np.array_equal(va, vb)):
                return False
    return True


def _trial_rows(run_dir: Path) -> list[dict]:
    with open(run_dir / "results.csv", newline="", encoding="utf-8") as f:
        return [{k: v for k, v in r.items() if "wall" not in k} for r in csv.DictReader(f)]


def _train(data: Path, out: Path) -> Path:
    from assemblykit.data import load_dataset
    from assemblykit.tasks.peg import train_predictor

    ds = load_dataset(data)
    train_predictor(ds, "dnn-regression", out, inputs="joint_torques", quick=True, seed=0,
                    device="cpu")  # fmt: skip
    return out


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2, help="the count compared with 1")
    ap.add_argument("--trials", type=int, default=40, help="assemble peg start states")
    ap.add_argument("--json", help="write the figures here")
    args = ap.parse_args(argv)
    if args.workers < 2:
        ap.error("--workers must be >= 2 (it is compared with 1)")
    from assemblykit.sim.record import available_cpus

    load_start = _load()
    counts = (1, args.workers)
    res: dict = {"workers": list(counts), "cpus": available_cpus(), "threads_per_process": 1}
    with tempfile.TemporaryDirectory(prefix="assemblykit-scaleout-") as t:
        tmp = Path(t)
        sim = {"wall_s": {}, "cpu_s": {}, "config": "121 positions, seed 001 protocol"}
        for w in counts:
            _, sim["wall_s"][str(w)], sim["cpu_s"][str(w)] = _run(
                ["simulate", "peg", "--seed", "0", "--workers", str(w),
                 "--no-progress", "--out", str(tmp / f"peg-w{w}.h5")]
            )  # fmt: skip
        sim["identical"] = _same_peg(tmp / "peg-w1.h5", tmp / f"peg-w{args.workers}.h5")
        res["simulate"] = sim

        model = _train(tmp / "peg-w1.h5", tmp / "predictor")
        asm = {"wall_s": {}, "cpu_s": {},
               "config": f"{args.trials} trials x {' + '.join(STRATEGIES)}, joint-torque DNN, "
                         "6 s limit"}  # fmt: skip
        rows, success = {}, {}
        for w in counts:
            cmd = ["assemble", "peg", "--model", str(model), "--trials", str(args.trials),
                   "--seed", "0", "--time-limit", "6", "--workers", str(w), "--predictor",
                   "torch", "--no-gif", "--json", "--out", str(tmp / f"assemble-w{w}")]  # fmt: skip
            for s in STRATEGIES:
                cmd += ["--strategy", s]
            out, asm["wall_s"][str(w)], asm["cpu_s"][str(w)] = _run(cmd)
            doc = json.loads(out[out.index("{") :])
            rows[w] = _trial_rows(Path(doc["run_dir"]))
            success[str(w)] = {k: v["success_rate"] for k, v in doc["strategies"].items()}
        asm["identical"] = rows[1] == rows[args.workers] and len(rows[1]) > 0
        asm["success_rate"] = success
        res["assemble"] = asm
    res["load_average"] = {"start": load_start, "end": _load()}
    for part in ("simulate", "assemble"):
        r = res[part]
        r["speedup"] = r["wall_s"]["1"] / r["wall_s"][str(args.workers)]

    print(
        f"scale-out on {res['cpus']} usable CPUs, 1 thread per process; load average "
        f"(1/5/15 min) {'/'.join(map(str, load_start))} at start, "
        f"{'/'.join(map(str, res['load_average']['end']))} at end"
    )
    print(f"{'command':<14} {'workers':>7} {'wall s':>8} {'cpu s':>8} {'speed-up':>9}  identical")
    for part in ("simulate", "assemble"):
        r = res[part]
        for w in counts:
            sp = f"{r['wall_s']['1'] / r['wall_s'][str(w)]:.2f}x"
            same = "yes" if r["identical"] else "NO"
            print(f"{part + ' peg':<14} {w:>7d} {r['wall_s'][str(w)]:>8.1f} "
                  f"{r['cpu_s'][str(w)]:>8.1f} {sp:>9}  {same if w > 1 else '—'}")  # fmt: skip
        print(f"  ({r['config']})")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2), encoding="utf-8")
    if not (res["simulate"]["identical"] and res["assemble"]["identical"]):
        print("outputs differ between worker counts", file=sys.stderr)
        sys.exit(1)
    return res


if __name__ == "__main__":
    main()

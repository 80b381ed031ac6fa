"""Speed of the peg-in-hole twin (seed 001 §4.2 protocol): real-time factor and scaling.

Runs ``--episodes`` positions of the full protocol (0.5 mm/s descent, 2000 ms hold at 30 N,
1 ms physics step, 500 Hz recording) in this process, then with ``--workers`` processes,
and prints simulated seconds per wall-clock second and the speed-up. The target is >= 20x
real time per core. ``--full`` runs all 121 positions (the seed's dataset) once per setting.

    python benchmarks/twin.py                 # 8 episodes, 1 and 2 workers
    python benchmarks/twin.py --full          # the 121-position protocol
    python benchmarks/twin.py --episodes 4 --json twin.json   # also write the figures

Physics steps per CPU second are ``sim s / timestep / cpu s`` of the single-process loop.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from assemblykit.sim.peg import PegConfig, peg_episode, simulate_peg


def _positions(n: int) -> tuple[tuple[float, float], ...]:
    grid = PegConfig().grid()
    # a seeded spread over the grid, always with the centre (the longest episode: it inserts)
    rest = np.random.default_rng(0).permutation(np.delete(np.arange(len(grid)), 60))
    idx = np.r_[60, rest[: max(n - 1, 0)]]
    return tuple(tuple(map(float, grid[i])) for i in idx)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--full", action="store_true", help="all 121 positions")
    ap.add_argument("--json", help="write the figures here")
    args = ap.parse_args(argv)
    cfg = PegConfig() if args.full else PegConfig(positions_mm=_positions(args.episodes))
    n = len(cfg.grid())

    # per core: the episode function alone, no process start-up or file writing. On a
    # shared machine wall time includes other processes' turns, so CPU time is given too.
    t0, c0 = time.perf_counter(), time.process_time()
    sim = 0.0
    for i, off in enumerate(cfg.grid()):
        ds = peg_episode(
            {"config": cfg.to_dict(), "index": i, "position": i, "offset_mm": off.tolist()}
        )
        sim += float(ds.lengths[0]) / cfg.record_hz
    rows = [("episode loop, 1 process", n, sim, time.perf_counter() - t0, time.process_time() - c0)]

    runs = {}
    for w in sorted({1, args.workers}):
        before = os.times()
        t0 = time.perf_counter()
        simulate_peg(cfg, None, workers=w, progress=False, verbose=False)
        runs[w] = time.perf_counter() - t0
        after = os.times()
        cpu = sum(getattr(after, k) - getattr(before, k) for k in ("user", "system"))
        cpu += sum(
            getattr(after, k) - getattr(before, k) for k in ("children_user", "children_system")
        )
        rows.append((f"simulate_peg, {w} worker(s)", n, sim, runs[w], cpu))

    print(
        f"peg-in-hole twin: physics step {cfg.timestep * 1e3:g} ms, record {cfg.record_hz:g} Hz, "
        f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}"
    )
    head = f"{'setting':<28} {'episodes':>8} {'sim s':>8} {'wall s':>8} {'cpu s':>8}"
    print(head + f" {'sim-s/wall-s':>13} {'sim-s/cpu-s':>12}")
    for name, k, s, w, c in rows:
        print(f"{name:<28} {k:>8d} {s:>8.1f} {w:>8.2f} {c:>8.2f} {s / w:>13.1f} {s / c:>12.1f}")
    if args.workers > 1:
        print(f"speed-up (wall) {args.workers} workers vs 1: {runs[1] / runs[args.workers]:.2f}x")
    rtf = sim / rows[0][4]
    steps = sim / cfg.timestep / rows[0][4]
    print(f"physics steps per CPU second: {steps:,.0f}")
    print(f"real-time factor per core (CPU time): {rtf:.1f}x (target >= 20x)")
    res = {
        "episodes": n,
        "sim_s": sim,
        "timestep_s": cfg.timestep,
        "steps_per_cpu_s": steps,
        "realtime_factor_per_core": rtf,
        "realtime_factor_wall_1proc": sim / rows[0][3],
        "simulate_wall_s": {str(w): t for w, t in runs.items()},
        "speedup": runs[1] / runs[args.workers] if args.workers > 1 else None,
        "cpus": os.cpu_count(),
        "load_average": os.getloadavg()[0],
    }
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(res, f, indent=2)
    return res


if __name__ == "__main__":
    main()

"""Speed and memory of assemblykit's series->image encodings against pyts.

Run::

    python benchmarks/encodings.py                 # (2000, 150) float64, 1 torch thread
    python benchmarks/encodings.py --threads 2 --repeats 5

For each encoding, our torch module (CPU, warm: one untimed call first) and pyts's transformer
encode the same random float64 series in the same process; the best of ``--repeats`` wall
times gives the throughput in series/s. pyts's import time (numba compiles its kernels at
import) is reported separately and is not part of any throughput.

Memory is the peak resident-set growth of one call, measured in a fresh subprocess per
implementation: glibc is told to return freed memory at once (``MALLOC_MMAP_THRESHOLD_``,
``MALLOC_TRIM_THRESHOLD_``), the kernel's high-water mark is reset (``/proc/self/clear_refs``)
after the input exists, and the peak is ``VmHWM - VmRSS`` (output included). This is one
metric for both sides: tracemalloc sees numpy's buffers but not torch's, so it is printed for
pyts only, as a cross-check. A number is a measurement, not a hard bound.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

# name -> (our module factory args, pyts class path, pyts kwargs); parameters follow seed 000
# (GAF halves the length by PAA; MTF keeps it; RP with and without a threshold).
CASES: dict[str, tuple[str, dict, str, dict]] = {
    "paa": (
        "PAAModule",
        dict(window_size=3),
        "approximation.PiecewiseAggregateApproximation",
        dict(window_size=3),
    ),
    "rp": ("RecurrencePlotModule", dict(), "image.RecurrencePlot", dict()),
    "rp-point": (
        "RecurrencePlotModule",
        dict(dimension=3, time_delay=2, threshold="point", percentage=10),
        "image.RecurrencePlot",
        dict(dimension=3, time_delay=2, threshold="point", percentage=10),
    ),
    "gasf": (
        "GramianAngularFieldModule",
        dict(image_size=0.5, method="summation"),
        "image.GramianAngularField",
        dict(image_size=0.5, method="summation"),
    ),
    "gadf": (
        "GramianAngularFieldModule",
        dict(image_size=0.5, method="difference"),
        "image.GramianAngularField",
        dict(image_size=0.5, method="difference"),
    ),
    "mtf": (
        "MarkovTransitionFieldModule",
        dict(image_size=1.0, n_bins=8),
        "image.MarkovTransitionField",
        dict(image_size=1.0, n_bins=8),
    ),
}


def make_input(n: int, length: int, seed: int) -> np.ndarray:
    return np.cumsum(np.random.default_rng(seed).normal(size=(n, length)), axis=1)


def build(impl: str, name: str):
    """A callable ``f(X) -> images`` for ``impl`` ('ours' or 'pyts')."""
    cls_name, ours_kw, pyts_path, pyts_kw = CASES[name]
    if impl == "ours":
        import torch

        import assemblykit.encode as enc

        module = getattr(enc, cls_name)(**ours_kw)

        def run(X):
            with torch.no_grad():
                return module(torch.from_numpy(X))

        return run
    import importlib

    sub, cls = pyts_path.rsplit(".", 1)
    est = getattr(importlib.import_module(f"pyts.{sub}"), cls)(**pyts_kw)
    return est.fit_transform


def best_time(fn, X, repeats: int) -> float:
    fn(X)  # warm
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(X)
        times.append(time.perf_counter() - t0)
    return min(times)


def _status_kb(field: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise RuntimeError(f"{field} not in /proc/self/status")


def _memory_worker(impl: str, names: list[str], n: int, length: int, seed: int, threads: int):
    """Child process: print JSON {name: {"rss_peak_mb", "tracemalloc_peak_mb"}}."""
    import ctypes
    import tracemalloc

    import torch

    torch.set_num_threads(threads)
    libc = ctypes.CDLL("libc.so.6")
    X = make_input(n, length, seed)
    result = {}
    for name in names:
        fn = build(impl, name)
        fn(X[:8])  # import-time and first-call allocations are not the call's
        gc.collect()
        libc.malloc_trim(0)
        base = _status_kb("VmRSS")
        Path("/proc/self/clear_refs").write_text("5")
        out = fn(X)
        peak = _status_kb("VmHWM") - base
        del out
        gc.collect()
        libc.malloc_trim(0)
        entry = {"rss_peak_mb": peak / 1024}
        if impl == "pyts":
            tracemalloc.start()
            out = fn(X)
            entry["tracemalloc_peak_mb"] = tracemalloc.get_traced_memory()[1] / 2**20
            tracemalloc.stop()
            del out
        result[name] = entry
    print(json.dumps(result))


def measure_memory(impl: str, names, args) -> dict:
    env = dict(os.environ, MALLOC_MMAP_THRESHOLD_="65536", MALLOC_TRIM_THRESHOLD_="0")
    cmd = [
        sys.executable,
        __file__,
        "--memory-worker",
        impl,
        "--n",
        str(args.n),
        "--length",
        str(args.length),
        "--seed",
        str(args.seed),
        "--threads",
        str(args.threads),
        "--only",
        ",".join(names),
    ]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=2000, help="number of series")
    parser.add_argument("--length", type=int, default=150, help="series length")
    parser.add_argument("--repeats", type=int, default=3, help="timed calls (best is kept)")
    parser.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch CPU threads (pyts's kernels are serial; 1 is like for like)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--only", default=",".join(CASES), help="comma-separated case names")
    parser.add_argument("--no-memory", action="store_true", help="skip the memory subprocesses")
    parser.add_argument("--memory-worker", choices=["ours", "pyts"], help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    names = [s for s in args.only.split(",") if s]
    unknown = set(names) - set(CASES)
    if unknown:
        parser.error(f"unknown cases {sorted(unknown)}; known: {', '.join(CASES)}")
    if args.memory_worker:
        _memory_worker(args.memory_worker, names, args.n, args.length, args.seed, args.threads)
        return

    import torch

    torch.set_num_threads(args.threads)
    X = make_input(args.n, args.length, args.seed)
    t0 = time.perf_counter()
    import pyts.approximation  # noqa: F401
    import pyts.image  # noqa: F401

    pyts_import = time.perf_counter() - t0

    print(
        f"input: random walks ({args.n}, {args.length}) float64; torch {torch.__version__} "
        f"with {torch.get_num_threads()} CPU thread(s); best of {args.repeats} warm calls"
    )
    print(f"pyts import (numba compilation): {pyts_import:.1f} s  (not in any throughput)")
    memory = {}
    if not args.no_memory:
        memory = {impl: measure_memory(impl, names, args) for impl in ("ours", "pyts")}

    header = (
        f"{'encoding':<9} {'ours series/s':>14} {'pyts series/s':>14} {'speed-up':>9} "
        f"{'ours peak MB':>13} {'pyts peak MB':>13} {'pyts tracemalloc MB':>20}"
    )
    print(header)
    print("-" * len(header))
    for name in names:
        t_ours = best_time(build("ours", name), X, args.repeats)
        t_pyts = best_time(build("pyts", name), X, args.repeats)
        row = (
            f"{name:<9} {args.n / t_ours:>14,.0f} {args.n / t_pyts:>14,.0f} "
            f"{t_pyts / t_ours:>8.2f}x"
        )
        if memory:
            m_ours, m_pyts = memory["ours"][name], memory["pyts"][name]
            row += (
                f" {m_ours['rss_peak_mb']:>13.0f} {m_pyts['rss_peak_mb']:>13.0f} "
                f"{m_pyts['tracemalloc_peak_mb']:>20.0f}"
            )
        print(row)


if __name__ == "__main__":
    main()

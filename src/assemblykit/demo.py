"""``make demo``: every task that has landed, in quick configs, on shipped real data and
the embedded digital twin. Writes ``runs/demo/<timestamp>/report.md`` (+ ``.html``) that
links each stage's own run directory, and prints where it is.

Run with ``python -m assemblykit.demo [--out runs] [--only STAGE ...]``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path

from assemblykit.evaluate import Report, make_run_dir

Stage = Callable[[Path, Report], None]
STAGES: dict[str, Stage] = {}


def stage(name: str) -> Callable[[Stage], Stage]:
    def deco(fn: Stage) -> Stage:
        STAGES[name] = fn
        return fn

    return deco


@stage("encodings")
def _encodings(root: Path, rep: Report) -> None:
    from assemblykit.data._loaders import load
    from assemblykit.encode.gallery import draw_gallery

    ds = load("GunPoint")
    path = draw_gallery(
        ds.X,
        ds.y,
        ds.class_names,
        ["rp", "gasf", "gadf", "mtf"],
        root / "gallery_gunpoint.png",
        n_per_class=2,
        title="GunPoint",
    )
    rep.heading("Encodings (seed 000 §3.7) on GunPoint")
    rep.figure(path, "GunPoint series and their RP, GASF, GADF and MTF images, per class")


@stage("knn-dtw")
def _knn_dtw(root: Path, rep: Report) -> None:
    from assemblykit.tasks.bench import BenchConfig, run_bench

    windows = (0.0, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0)
    cfg = BenchConfig(
        dataset="GunPoint",
        models=[f"knn-dtw:window={w}" for w in windows],
        split="archive",
        seeds=1,
        out=str(root / "runs"),
    )
    doc = run_bench(cfg)
    rep.heading("kNN-DTW Sakoe-Chiba window sweep (GunPoint, official split)")
    rep.text("UCR archive published: 1NN-ED 0.9133, 1NN-DTW (full window) 0.9067.")
    rep.table(
        ["model", "test accuracy", "fit+predict s"],
        [
            [m["spec"], m["test_accuracy"], m["fit_seconds"] + m["predict_seconds"]]
            for m in doc["models"]
        ],
    )
    _plot_sweep(
        root / "knn_dtw_window_sweep.png", windows, [m["test_accuracy"] for m in doc["models"]]
    )
    rep.figure(root / "knn_dtw_window_sweep.png", "test accuracy vs Sakoe-Chiba window (fraction)")
    rep.text(f"run directory: {doc['run_dir']}")


def _plot_sweep(path: Path, windows, accs) -> None:
    from assemblykit.evaluate._plots import _plt, _save

    plt = _plt()
    fig, ax = plt.subplots(figsize=(5, 3))
    ax.plot(windows, accs, "o-")
    ax.set_xlabel("window (fraction of length)")
    ax.set_ylabel("test accuracy")
    ax.grid(alpha=0.3)
    _save(fig, path)


def main(argv: list[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default="runs")
    parser.add_argument("--only", nargs="*", choices=sorted(STAGES))
    args = parser.parse_args(argv)
    root = make_run_dir(args.out, "demo")
    rep = Report("assemblykit demo")
    rep.text(
        "Every landed task in its quick configuration. Each stage's own run directory "
        "holds its config.toml, results.csv, metrics.json and figures."
    )
    timings = []
    for name, fn in STAGES.items():
        if args.only and name not in args.only:
            continue
        print(f"== demo stage: {name}", flush=True)
        t0 = time.perf_counter()
        fn(root, rep)
        timings.append([name, time.perf_counter() - t0])
    rep.heading("Stage timings")
    rep.table(["stage", "seconds"], timings)
    md, html = rep.write(root)
    print(f"demo report: {md} (and {html})")
    return md


if __name__ == "__main__":
    main()

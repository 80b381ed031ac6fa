"""Full (non-quick) model-zoo comparison on shipped real datasets, beside published figures.

For each dataset the paper configuration of every model is benchmarked with
``assemblykit.tasks.bench.run_bench`` on the official train/test split over ``--seeds``
seeds, and its mean test accuracy is printed beside the accuracy that the model's own
paper reports for the same dataset where one exists, so a reader sees whether our
implementations reach theirs.

Published figures (test accuracy, official UCR 2018 split unless noted):
- 1NN-DTW (full window) and 1NN-ED: the UCR Time Series Archive 2018 summary table
  (Dau et al. 2019), error rates converted to accuracy.
- InceptionTime: Ismail Fawaz et al. 2020, results-InceptionTime-128.csv of the authors'
  repository (ensemble of 5, default split).
- MiniRocket: Dempster et al. 2021, results_ucr109_mean.csv of the authors' repository:
  the mean over 30 resamples (the first being the default split), so differences of a
  percent or two against one default-split run are expected.

Full configs are slow on a CPU (InceptionTime trains 5 networks for 1500 epochs each):
restrict with ``--models`` / ``--datasets`` or use ``--quick`` for a smoke run.

    python benchmarks/zoo.py --datasets GunPoint ItalyPowerDemand --seeds 3
"""

from __future__ import annotations

import argparse
import json
import sys
import time

PUBLISHED = {
    "knn-dtw:window=1.0": {
        "GunPoint": 0.9067,
        "ItalyPowerDemand": 0.9504,
        "Coffee": 1.0,
        "OSULeaf": 0.5909,
        "ArrowHead": 0.7029,
    },
    "knn-dtw:window=0": {
        "GunPoint": 0.9133,
        "ItalyPowerDemand": 0.9553,
        "Coffee": 1.0,
        "OSULeaf": 0.5207,
        "ArrowHead": 0.8000,
    },
    "inceptiontime": {
        "GunPoint": 1.0,
        "ItalyPowerDemand": 0.9650,
        "Coffee": 1.0,
        "OSULeaf": 0.9421,
        "ArrowHead": 0.8457,
        "ACSF1": 0.92,
        "PigCVP": 0.9615,
        "PickupGestureWiimoteZ": 0.76,
    },
    "minirocket": {
        "GunPoint": 0.9924,
        "ItalyPowerDemand": 0.9596,
        "Coffee": 0.9988,
        "OSULeaf": 0.9576,
        "ArrowHead": 0.8810,
        "ACSF1": 0.8223,
        "PigCVP": 0.9186,
    },
}

DEFAULT_MODELS = [
    "rp-cnn:head=softmax",
    "rp-cnn:head=l2svm,optimizer=adam",
    "rp-cnn:head=l2svm,optimizer=sgd",
    "gasf-cnn",
    "gadf-cnn",
    "mtf-cnn",
    "lstm",
    "lstm-fcn",
    "knn-dtw:window=1.0",
    "knn-dtw:window=0",
    "minirocket",
    "inceptiontime",
]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--datasets", nargs="+", default=["GunPoint", "ItalyPowerDemand", "Coffee"])
    ap.add_argument("--models", nargs="+", default=DEFAULT_MODELS)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument(
        "--quick", action="store_true", help="quick configs (smoke run, not the comparison)"
    )
    ap.add_argument("--out", default="benchmarks/out/zoo")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)

    from assemblykit.evaluate._report import fmt
    from assemblykit.tasks.bench import BenchConfig, run_bench

    rows = []
    for name in args.datasets:
        t0 = time.perf_counter()
        doc = run_bench(
            BenchConfig(
                dataset=name,
                models=args.models,
                split="archive",
                seeds=args.seeds,
                quick=args.quick,
                out=args.out,
            ),
            progress=not args.json,
        )
        for m in doc["models"]:
            pub = PUBLISHED.get(m["spec"], {}).get(name)
            rows.append(
                {
                    "dataset": name,
                    "model": m["spec"],
                    "ours": m["test_accuracy"],
                    "ci95": m["test_accuracy_ci95"],
                    "published": pub,
                    "difference": None if pub is None else m["test_accuracy"] - pub,
                    "fit_seconds": m["fit_seconds"],
                }
            )
        print(
            f"# {name}: {time.perf_counter() - t0:.0f} s, run directory {doc['run_dir']}",
            file=sys.stderr,
        )
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(
        f"{'dataset':18s} {'model':36s} {'ours':>7s} {'95% CI':>18s} {'published':>9s} {'diff':>7s} {'fit s':>7s}"
    )
    for r in rows:
        print(
            f"{r['dataset']:18s} {r['model']:36s} {fmt(r['ours']):>7s} {fmt(r['ci95']):>18s} "
            f"{fmt(r['published']):>9s} {fmt(r['difference']):>7s} {r['fit_seconds']:7.1f}"
        )
    print("quick configs: not comparable with published figures" if args.quick else "paper configs")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

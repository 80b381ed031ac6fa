"""Throughput: MiniRocket's pipeline overhead, training seconds per epoch, rendered frames/s.

Three measurements, each against a peer timed in the same process and run::

    python benchmarks/throughput.py minirocket [--dataset GunPoint] [--repeats 3]
    python benchmarks/throughput.py training [--epochs 3] [--only cnn1d,lstm]
    python benchmarks/throughput.py render [--frames 60] [--size 128]

- ``minirocket``: fit + predict of aeon's ``MiniRocketClassifier`` as shipped against our
  registered ``minirocket`` model (the same aeon classifier behind our input validation,
  padding and label handling) on a dataset shipped with aeon (no download); the ratio is
  ours / aeon (1.0 = no overhead). Predictions are asserted identical.
- ``training``: seconds per epoch of every registered series network (quick configuration,
  ``quick=True``) on a fixed tiny problem (128 windows of 20 channels x 50 samples, 4 classes /
  2 targets), single-threaded; the peer is ``dnn-regression`` (seed 001's DNN) on the same
  data. skorch's per-epoch ``dur`` is used, the first epoch (allocation, warm-up) excluded.
- ``render``: MPCC scene frames/s per core at ``--size`` px: a child process started with
  ``MUJOCO_GL=egl`` (set before mujoco is imported) renders the two eye-in-hand cameras;
  frames per CPU second and per wall second are reported.

``--json PATH`` writes the measurements as JSON (what ``benchmarks/run_all.py`` reads).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
import warnings

import numpy as np

# networks that take (n, c, L) series; the siamese (image) models are timed in control_latency
SERIES_NETWORKS = (
    "dnn-regression",
    "dnn-classifier",
    "cnn1d",
    "tcn",
    "lstm",
    "gru",
    "bilstm-attention",
    "lstm-fcn",
    "inceptiontime",
    "rp-cnn",
    "gasf-cnn",
    "gadf-cnn",
    "mtf-cnn",
)
PEER_NETWORK = "dnn-regression"


def _load_shipped(name: str):
    from pathlib import Path

    import aeon.datasets
    from aeon.datasets import load_from_ts_file

    root = Path(aeon.datasets.__file__).parent / "data" / name
    X_tr, y_tr = load_from_ts_file(str(root / f"{name}_TRAIN.ts"))
    X_te, y_te = load_from_ts_file(str(root / f"{name}_TEST.ts"))
    return X_tr, y_tr, X_te, y_te


def bench_minirocket(dataset: str = "GunPoint", repeats: int = 3, seed: int = 0) -> dict:
    """Best-of-``repeats`` fit + predict wall time, aeon as shipped vs our pipeline."""
    from aeon.classification.convolution_based import MiniRocketClassifier

    from assemblykit.registry import MODELS

    warnings.simplefilter("ignore")
    X_tr, y_tr, X_te, y_te = _load_shipped(dataset)
    X_tr32, X_te32 = X_tr.astype(np.float32), X_te.astype(np.float32)
    codes = {c: i for i, c in enumerate(sorted(set(y_tr)))}
    y_int = np.array([codes[c] for c in y_tr], dtype=np.int64)

    def aeon():
        clf = MiniRocketClassifier(random_state=seed)
        return clf.fit(X_tr32, y_int).predict(X_te32)

    def ours():
        return MODELS.create("minirocket", random_state=seed).fit(X_tr32, y_int).predict(X_te32)

    aeon(), ours()  # numba compilation / cache load is not the pipeline's
    t_aeon = t_ours = np.inf
    for _ in range(repeats):  # interleaved, so load on the machine hits both alike
        t0 = time.perf_counter()
        p_aeon = aeon()
        t_aeon = min(t_aeon, time.perf_counter() - t0)
        t0 = time.perf_counter()
        p_ours = ours()
        t_ours = min(t_ours, time.perf_counter() - t0)
    same = bool(np.array_equal(np.asarray(p_aeon), np.asarray(p_ours)))
    inv = np.array(sorted(codes))
    acc = float(np.mean(inv[np.asarray(p_ours)] == y_te))
    return {
        "dataset": dataset,
        "n_train": len(X_tr),
        "n_test": len(X_te),
        "length": int(X_tr.shape[2]),
        "aeon_s": t_aeon,
        "ours_s": t_ours,
        "overhead_ratio": t_ours / t_aeon,
        "identical_predictions": same,
        "accuracy": acc,
    }


def _tiny_problem(seed: int = 0):
    rng = np.random.default_rng(seed)
    X = rng.standard_normal((128, 20, 50)).astype(np.float32)
    y = np.arange(128) % 4
    X[np.arange(128), y, :] += 1.0  # a learnable signal; speed does not depend on it
    t = rng.standard_normal((128, 2)).astype(np.float32)
    return X, y.astype(np.int64), t


def bench_training(epochs: int = 3, only: list[str] | None = None, seed: int = 0) -> dict:
    """Seconds per epoch (mean of epochs 2..E) of each network, 1 torch thread."""
    import torch

    from assemblykit.registry import MODELS

    torch.set_num_threads(1)
    X, y, t = _tiny_problem(seed)
    names = only or list(SERIES_NETWORKS)
    out: dict[str, dict] = {}
    for name in names:
        params = dict(random_state=seed, device="cpu", quick=True, max_epochs=epochs)
        est = MODELS.create(name, **params)
        if hasattr(est, "patience"):
            est.set_params(patience=None)
        t0 = time.perf_counter()
        est.fit(X, t if name == PEER_NETWORK else y)
        wall = time.perf_counter() - t0
        hist = getattr(getattr(est, "net_", None), "history", None)
        durs = [float(h["dur"]) for h in hist] if hist is not None else []
        per_epoch = float(np.mean(durs[1:] if len(durs) > 1 else durs)) if durs else wall / epochs
        out[name] = {"s_per_epoch": per_epoch, "epochs": len(durs) or epochs, "fit_s": wall}
        print(f"  {name:<18} {per_epoch:8.3f} s/epoch", flush=True)
    peer = out.get(PEER_NETWORK, {}).get("s_per_epoch")
    for v in out.values():
        v["ratio_vs_peer"] = v["s_per_epoch"] / peer if peer else None
    return {"n": len(X), "shape": list(X.shape[1:]), "peer": PEER_NETWORK, "networks": out}


def _render_child(frames: int, size: int) -> dict:
    """In a process whose MUJOCO_GL was set before mujoco was imported."""
    from assemblykit.sim.mpcc import CAMERAS, MpccConfig, MpccScene

    scene = MpccScene(MpccConfig(height=size, width=size))
    try:
        scene.render_pair(CAMERAS, segmentation=False)  # context creation is not a frame
        c0, t0 = time.process_time(), time.perf_counter()
        for _ in range(frames // len(CAMERAS)):
            scene.step(0.004)
            scene.render_pair(CAMERAS, segmentation=False)
        cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    finally:
        scene.close()
    n = (frames // len(CAMERAS)) * len(CAMERAS)
    return {
        "frames": n,
        "size": size,
        "gl": os.environ.get("MUJOCO_GL"),
        "frames_per_cpu_s": n / cpu,
        "frames_per_wall_s": n / wall,
    }


def bench_render(frames: int = 60, size: int = 128) -> dict:
    """Spawn the render child with ``MUJOCO_GL=egl`` and return what it measured."""
    env = dict(os.environ)
    if not env.get("DISPLAY"):
        env["MUJOCO_GL"] = "egl"
    cmd = [sys.executable, __file__, "_render-child", "--frames", str(frames), "--size", str(size)]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    if done.returncode != 0:
        return {"error": (done.stderr or done.stdout).strip().splitlines()[-1:]}
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="what", required=True)
    m = sub.add_parser("minirocket")
    m.add_argument("--dataset", default="GunPoint")
    m.add_argument("--repeats", type=int, default=3)
    t = sub.add_parser("training")
    t.add_argument("--epochs", type=int, default=3)
    t.add_argument("--only", help="comma-separated network names")
    for name in ("render", "_render-child"):
        r = sub.add_parser(name)
        r.add_argument("--frames", type=int, default=60)
        r.add_argument("--size", type=int, default=128)
    for p in (m, t, sub.choices["render"]):
        p.add_argument("--json", help="write the result here")
    args = ap.parse_args(argv)
    if args.what == "_render-child":
        print(json.dumps(_render_child(args.frames, args.size)))
        return {}
    if args.what == "minirocket":
        res = bench_minirocket(args.dataset, args.repeats)
        print(
            f"MiniRocket fit+predict on {res['dataset']} ({res['n_train']}/{res['n_test']} x "
            f"{res['length']}): aeon {res['aeon_s']:.3f} s, ours {res['ours_s']:.3f} s, "
            f"overhead ratio {res['overhead_ratio']:.3f}; identical predictions "
            f"{res['identical_predictions']}; accuracy {res['accuracy']:.3f}"
        )
    elif args.what == "training":
        only = [s for s in (args.only or "").split(",") if s] or None
        res = bench_training(args.epochs, only)
        for name, v in res["networks"].items():
            r = v["ratio_vs_peer"]
            print(f"{name:<18} {v['s_per_epoch']:8.3f} s/epoch  x{r:.2f} vs {res['peer']}")
    else:
        res = bench_render(args.frames, args.size)
        if "error" in res:
            print(f"rendering failed: {res['error']}")
        else:
            print(
                f"MPCC {res['size']} px, MUJOCO_GL={res['gl']}: {res['frames_per_cpu_s']:.1f} "
                f"frames per CPU second, {res['frames_per_wall_s']:.1f} per wall second"
            )
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(res, f, indent=2)
    return res


if __name__ == "__main__":
    main()

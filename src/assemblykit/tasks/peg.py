"""Seed 001 peg-in-hole: learning the position error from forces and joint torques.

- :func:`peg_windows` turns the collection's hold windows ``(n, 20, T)`` into short windows
  ``(n * k, c, W)`` of the selected inputs (Eq. 1 subsets), which is what the controller
  sees at its 20 ms cycle (``W = 10`` samples at 500 Hz); windows of one episode share its
  group, so no split puts one episode on both sides.
- :func:`train_predictor` fits a model spec on windows and saves a predictor directory that
  ``assemblykit assemble peg --model DIR`` runs.
- :func:`input_ablation` compares input sets (all inputs; TCP F/T only; joint torques only,
  seed 001 §4.3) for the regressor (MAE [mm]) and the classifier (accuracy) on one split.
- :func:`generalisation` trains with the hole at one place and tests (a) on held-out
  positions of the same place and (b) with the hole moved to places not seen in training,
  side by side per input set. A joint-torque model that has learned *where the arm is*
  rather than *where the peg is relative to the hole* fails (b).

Split: 60/20/20 train/validation/test by grid position (seed 001 §4.3), with
:func:`assemblykit.data.train_val_test_split` on the episodes' groups; the validation part
is the networks' early-stopping set when they are refitted inside ``tune`` and is otherwise
merged into training.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from assemblykit.control.predictor import INPUT_SETS, Predictor, channel_index, input_channels
from assemblykit.errors import DataError

__all__ = [
    "PEG_PROTOCOLS",
    "generalisation",
    "input_ablation",
    "peg_windows",
    "run_peg_bench",
    "split_positions",
    "train_predictor",
]


def peg_windows(
    ds: Any,
    *,
    inputs: str | Sequence[str] = "all",
    window: int = 10,
    per_episode: int = 10,
    random_state: int = 0,
) -> Any:
    """Short windows of the selected inputs cut at random places of each hold window.

    Parameters
    ----------
    ds : Dataset
        The peg collection (``simulate_peg``): ``(n, 20, T)`` with the Eq. 1 channel names.
    inputs : str or sequence
        Input selection (:func:`assemblykit.control.predictor.input_channels`).
    window : int, default 10
        Samples per window (10 = 20 ms at 500 Hz, one control cycle).
    per_episode : int, default 10
        Windows per episode. A dataset whose samples are already ``window`` long (``simulate
        peg-slide``: one window per search cycle) has one window per sample, and each is
        taken once: ``per_episode`` copies of it would add nothing.
    random_state : int, default 0

    Returns
    -------
    Dataset
        ``(n * per_episode, c, window)``; ``y``, ``targets`` and ``groups`` repeated.
    """
    from assemblykit.data import Dataset

    if not 1 <= window <= ds.length:
        raise DataError(f"window must be in [1, {ds.length}] (the hold length), got {window}")
    names = input_channels(inputs)
    ci = channel_index(ds.channel_names, names, "the peg dataset")
    if ds.length == window:
        per_episode = 1
    rng = np.random.default_rng(random_state)
    starts = rng.integers(0, ds.length - window + 1, size=(len(ds), per_episode))
    idx = np.repeat(np.arange(len(ds)), per_episode)
    X = np.stack([ds.X[i][ci][:, s : s + window] for i, s in zip(idx, starts.ravel(), strict=True)])
    return Dataset(
        X=X,
        y=None if ds.y is None else ds.y[idx],
        class_names=ds.class_names,
        targets=None if ds.targets is None else ds.targets[idx],
        target_names=ds.target_names,
        target_units=ds.target_units,
        groups=(ds.groups if ds.groups is not None else np.arange(len(ds)))[idx],
        channel_names=names,
        channel_units=[ds.channel_units[i] for i in ci],
        sample_rate=ds.sample_rate,
        meta={
            **ds.meta,
            "windows": {"inputs": list(names), "window": window, "per_episode": per_episode},
        },
    )


def split_positions(ds: Any, *, random_state: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """60/20/20 train/validation/test episode indices by grid position (seed 001 §4.3)."""
    from assemblykit.data import train_val_test_split

    groups = ds.groups if ds.groups is not None else np.arange(len(ds))
    return train_val_test_split(len(ds), (0.6, 0.2, 0.2), groups=groups, random_state=random_state)


def _kind(spec: str) -> str:
    from assemblykit.registry import MODELS, parse_spec

    kind = MODELS.get(parse_spec(spec)[0]).tags.get("kind", "classifier")
    return "regressor" if kind == "regressor" else "classifier"


def _fit(spec: str, X: np.ndarray, ds_w: Any, *, seed: int, quick: bool, device: str):
    from assemblykit.tasks.bench import make_estimator

    est = make_estimator(spec, seed=seed, quick=quick, device=device)
    if _kind(spec) == "regressor":
        if ds_w.targets is None:
            raise DataError("the dataset has no targets (error vectors) to regress")
        return est.fit(X, ds_w.targets)
    if ds_w.y is None:
        raise DataError("the dataset has no error-area labels to classify")
    return est.fit(X, ds_w.y)


def _score(est: Any, kind: str, X: np.ndarray, ds_w: Any) -> dict[str, Any]:
    from assemblykit.evaluate import classification_metrics, regression_metrics

    if kind == "regressor":
        m = regression_metrics(ds_w.targets, np.asarray(est.predict(X)).reshape(len(X), -1))
        return {
            "mae_mm": float(np.mean(m["mae"])),
            "mae_per_axis_mm": m["mae"],
            "euclidean_mm": m["mean_euclidean_error"],
        }
    m = classification_metrics(ds_w.y, np.asarray(est.predict(X)), len(ds_w.class_names))
    return {"accuracy": m["accuracy"], "macro_f1": m["macro_f1"]}


def train_predictor(
    ds: Any,
    spec: str,
    out: str | Path | None = None,
    *,
    inputs: str | Sequence[str] = "all",
    window: int = 10,
    per_episode: int = 10,
    train_idx: np.ndarray | None = None,
    seed: int = 0,
    quick: bool = False,
    device: str = "auto",
) -> Predictor:
    """Fit ``spec`` on windows of ``ds`` (episodes ``train_idx``, default all) -> Predictor.

    With ``out`` the predictor is saved there (``predictor.json`` + ``model/``).
    """
    part = ds if train_idx is None else ds.subset(train_idx)
    w = peg_windows(part, inputs=inputs, window=window, per_episode=per_episode, random_state=seed)
    t0 = time.perf_counter()
    est = _fit(spec, w.X, w, seed=seed, quick=quick, device=device)
    kind = _kind(spec)
    pred = Predictor(
        est,
        channels=w.channel_names,
        window=window,
        kind=kind,
        class_names=ds.class_names if kind == "classifier" else (),
        target_names=ds.target_names if kind == "regressor" else (),
        target_units=ds.target_units if kind == "regressor" else (),
        info={
            "spec": spec,
            "inputs": inputs if isinstance(inputs, str) else list(inputs),
            "n_train_episodes": len(part),
            "fit_seconds": time.perf_counter() - t0,
            "dataset_config": ds.meta.get("config"),
        },
    )
    if out is not None:
        pred.save(out)
    return pred


def input_ablation(
    ds: Any,
    specs: Sequence[str] = ("dnn-regression", "dnn-classifier"),
    *,
    input_sets: Sequence[str] = tuple(INPUT_SETS),
    window: int = 10,
    per_episode: int = 10,
    seed: int = 0,
    quick: bool = False,
    device: str = "auto",
) -> list[dict[str, Any]]:
    """Test scores per (model spec, input set) on held-out grid positions.

    Returns one row per pair: ``spec``, ``inputs``, ``n_channels`` and ``mae_mm`` (regressors)
    or ``accuracy`` / ``macro_f1`` (classifiers), plus ``fit_seconds``.
    """
    tr, va, te = split_positions(ds, random_state=seed)
    train = np.concatenate([tr, va])
    rows = []
    for spec in specs:
        kind = _kind(spec)
        for inputs in input_sets:
            w_tr = peg_windows(
                ds.subset(train),
                inputs=inputs,
                window=window,
                per_episode=per_episode,
                random_state=seed,
            )
            w_te = peg_windows(
                ds.subset(te),
                inputs=inputs,
                window=window,
                per_episode=per_episode,
                random_state=seed + 1,
            )
            t0 = time.perf_counter()
            est = _fit(spec, w_tr.X, w_tr, seed=seed, quick=quick, device=device)
            fit_s = time.perf_counter() - t0
            rows.append(
                {
                    "spec": spec,
                    "inputs": inputs,
                    "n_channels": w_tr.n_channels,
                    **_score(est, kind, w_te.X, w_te),
                    "fit_seconds": fit_s,
                }
            )
    return rows


def generalisation(
    train_ds: Any,
    moved: dict[str, Any],
    specs: Sequence[str] = ("dnn-regression",),
    *,
    input_sets: Sequence[str] = tuple(INPUT_SETS),
    window: int = 10,
    per_episode: int = 10,
    seed: int = 0,
    quick: bool = False,
    device: str = "auto",
) -> list[dict[str, Any]]:
    """Same place vs moved hole, side by side per (spec, input set).

    Parameters
    ----------
    train_ds : Dataset
        Collection with the hole at its training place.
    moved : dict of name -> Dataset
        Collections with the hole moved (``PegConfig.hole_xyz_m`` changed); errors are
        relative to the moved hole, as the robot would be told where the hole is.

    Returns
    -------
    list of dict
        One row per (spec, inputs, protocol): ``protocol`` is ``"same place (held-out
        positions)"`` -- trained on 80 % of the positions, tested on the other 20 % -- or
        ``"moved: <name>"`` -- trained on all positions, tested on the moved collection.
    """
    tr, va, te = split_positions(train_ds, random_state=seed)
    rows = []
    for spec in specs:
        kind = _kind(spec)
        for inputs in input_sets:
            w_tr = peg_windows(
                train_ds.subset(np.concatenate([tr, va])),
                inputs=inputs,
                window=window,
                per_episode=per_episode,
                random_state=seed,
            )
            w_te = peg_windows(
                train_ds.subset(te),
                inputs=inputs,
                window=window,
                per_episode=per_episode,
                random_state=seed + 1,
            )
            est = _fit(spec, w_tr.X, w_tr, seed=seed, quick=quick, device=device)
            rows.append(
                {
                    "spec": spec,
                    "inputs": inputs,
                    "protocol": "same place (held-out positions)",
                    **_score(est, kind, w_te.X, w_te),
                }
            )
            w_all = peg_windows(
                train_ds, inputs=inputs, window=window, per_episode=per_episode, random_state=seed
            )
            est = _fit(spec, w_all.X, w_all, seed=seed, quick=quick, device=device)
            for name, mds in moved.items():
                w_m = peg_windows(
                    mds,
                    inputs=inputs,
                    window=window,
                    per_episode=per_episode,
                    random_state=seed + 2,
                )
                rows.append(
                    {
                        "spec": spec,
                        "inputs": inputs,
                        "protocol": f"moved: {name}",
                        **_score(est, kind, w_m.X, w_m),
                    }
                )
    return rows


# ---- bench protocols over repeated seeds -----------------------------------------------------

PEG_PROTOCOLS = ("peg-ablation", "peg-generalisation")


def _metric(kind: str) -> str:
    return "mae_mm" if kind == "regressor" else "accuracy"


def run_peg_bench(cfg: Any, *, progress: bool = True, run_dir: str | Path | None = None) -> dict:
    """``bench --protocol peg-ablation | peg-generalisation`` over ``cfg.seeds`` seeds.

    Each seed draws its own 60/20/20 split by grid position (and its own windows and
    initialisation); each (model, input set[, protocol]) row gets the mean and 95 %
    Student-t interval of its score over seeds: test MAE [mm] for regressors, accuracy
    for classifiers. ``peg-generalisation`` needs ``cfg.moved``: collections with the hole
    moved (``simulate peg --config`` with another ``hole_xyz_m``).
    """
    from assemblykit._io import json_safe, write_csv, write_json
    from assemblykit.data import load
    from assemblykit.evaluate import Report, make_run_dir, mean_ci
    from assemblykit.evaluate._plots import plot_accuracy_ci

    ds = load(cfg.dataset)
    for name in ("tau_ext1", "Fz"):
        if name not in ds.channel_names:
            raise DataError(
                f"{cfg.dataset}: not a peg collection (no {name!r} channel); "
                "the peg protocols need `assemblykit simulate peg` data"
            )
    moved: dict[str, Any] = {}
    if cfg.protocol == "peg-generalisation":
        if not cfg.moved:
            raise DataError("--protocol peg-generalisation needs at least one --moved dataset")
        for path in cfg.moved:
            mds = load(path)
            hole = (mds.meta.get("config") or {}).get("hole_xyz_m")
            moved[f"{Path(path).stem} (hole {hole})" if hole else Path(path).stem] = mds
    run = Path(run_dir) if run_dir else make_run_dir(cfg.out, cfg.protocol)
    run.mkdir(parents=True, exist_ok=True)
    cfg.to_toml(run / "config.toml")
    rows: list[dict[str, Any]] = []
    for seed in range(cfg.seeds):
        if progress:
            print(f"{cfg.protocol}: seed {seed + 1}/{cfg.seeds}", flush=True)
        if cfg.protocol == "peg-ablation":
            got = input_ablation(ds, cfg.models, seed=seed, quick=cfg.quick, device=cfg.device)
            for r in got:
                r["protocol"] = "held-out positions"
        else:
            got = generalisation(
                ds, moved, cfg.models, seed=seed, quick=cfg.quick, device=cfg.device
            )
        for r in got:
            r["seed"] = seed
            r.pop("mae_per_axis_mm", None)
        rows += got
        write_csv(run / "results.csv", rows)
    table: list[dict[str, Any]] = []
    keys = list(dict.fromkeys((r["spec"], r["inputs"], r["protocol"]) for r in rows))
    for spec, inputs, protocol in keys:
        mine = [
            r for r in rows if (r["spec"], r["inputs"], r["protocol"]) == (spec, inputs, protocol)
        ]
        metric = _metric(_kind(spec))
        vals = [r[metric] for r in mine]
        m, ci = mean_ci(vals, bounds=(0.0, 1.0) if metric == "accuracy" else (0.0, np.inf))
        table.append(
            {
                "spec": spec,
                "inputs": inputs,
                "protocol": protocol,
                "metric": metric,
                metric: m,
                f"{metric}_ci95": ci,
                f"{metric}_per_seed": vals,
                "label": f"{spec} | {inputs} | {protocol}",
            }
        )
    doc = json_safe(
        {
            "dataset": cfg.dataset,
            "protocol": cfg.protocol,
            "moved": list(cfg.moved),
            "seeds": cfg.seeds,
            "quick": cfg.quick,
            "split": "60/20/20 by grid position, one draw per seed (train + validation fit)",
            "rows": table,
            "run_dir": str(run),
        }
    )
    write_json(run / "metrics.json", doc)
    title = {
        "peg-ablation": "Input ablation (seed 001 §4.3): test scores on held-out grid positions",
        "peg-generalisation": "Generalisation: hole at the training place vs moved",
    }[cfg.protocol]
    rep = Report(
        f"{cfg.protocol}: {cfg.dataset} ({cfg.seeds} seeds{', quick' if cfg.quick else ''})"
    )
    rep.text(
        f"{len(ds)} episodes; windows of 10 samples (20 ms) of the selected inputs; "
        "mean and 95 % Student-t CI over seeds; a seed redraws the split, the windows and "
        "the initialisation."
    )
    rep.heading(title)
    for metric, unit in (("mae_mm", "test MAE [mm]"), ("accuracy", "test accuracy")):
        part = [t for t in table if t["metric"] == metric]
        if not part:
            continue
        rep.table(
            ["model", "inputs", "protocol", unit, "95% CI", "per seed"],
            [[t["spec"], t["inputs"], t["protocol"], t[metric], t[f"{metric}_ci95"],
              ", ".join(f"{v:.3g}" for v in t[f"{metric}_per_seed"])] for t in part],
        )  # fmt: skip
        fig = plot_accuracy_ci(
            part, run / f"{metric}_ci.png", metric=metric, title=title,
            xlim=(0.0, 1.0) if metric == "accuracy" else None, label_key="label",
        )  # fmt: skip
        rep.figure(fig, f"{unit}, mean and 95% CI over seeds")
    rep.write(run)
    return doc

"""``assemblykit bench``: fit and score models on one dataset over repeated seeds.

For each model spec and seed the model is fitted on the training part and scored on the
test part; one row per fit goes to ``results.csv`` as soon as the fit ends (so an
interrupted run keeps what it finished). Over seeds every score gets its mean and 95%
Student-t interval; every pair of models gets a paired test on their per-seed test
accuracies (:func:`assemblykit.evaluate.paired_test`).

Protocols: ``standard`` (below) or the peg protocols of seed 001 (``peg-ablation``,
``peg-generalisation``; :func:`assemblykit.tasks.peg.run_peg_bench`), which score
regressors by MAE and classifiers by accuracy on windows of the peg collection.

Splits: ``archive`` uses the dataset's official train/test split for every seed (only the
model's randomness changes); ``stratified`` draws one stratified split per seed;
``group`` draws one group-aware split per seed (samples sharing ``Dataset.groups`` never
straddle train and test).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import time
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from assemblykit._io import json_safe, write_csv, write_json
from assemblykit.config import Config
from assemblykit.errors import ConfigError, DataError
from assemblykit.registry import MODELS, parse_spec

SPLITS = ("archive", "stratified", "group")
_SCORES = (
    "test_accuracy",
    "train_accuracy",
    "mean_class_accuracy",
    "class_accuracy_std",
    "macro_f1",
    "test_loss",
    "train_loss",
    "fit_seconds",
    "predict_seconds",
)
# Scores that live in [0, 1]: their confidence intervals are clipped to it.
_UNIT_INTERVAL = ("test_accuracy", "train_accuracy", "mean_class_accuracy", "macro_f1")


@dataclasses.dataclass
class BenchConfig(Config):
    """What ``bench`` compares, on which data, under which protocol."""

    config_type: ClassVar[str] = "bench"

    dataset: str
    models: list[str]
    split: str = "archive"
    seeds: int = 3
    test_size: float = 0.25
    quick: bool = False
    device: str = "auto"
    znormalise: bool = False
    length_policy: str = "pad"
    out: str = "runs"
    figures: bool = True
    protocol: str = "standard"
    moved: list[str] = dataclasses.field(default_factory=list)

    def __post_init__(self) -> None:
        from assemblykit.tasks.peg import PEG_PROTOCOLS

        if not self.models:
            raise ConfigError("bench needs at least one --model")
        if self.protocol not in ("standard", *PEG_PROTOCOLS):
            raise ConfigError(
                f"protocol must be one of {('standard', *PEG_PROTOCOLS)}, got {self.protocol!r}"
            )
        if self.moved and self.protocol != "peg-generalisation":
            raise ConfigError("--moved datasets are used by --protocol peg-generalisation only")
        for spec in self.models:
            parse_spec(spec)
        if self.split not in SPLITS:
            raise ConfigError(f"split must be one of {SPLITS}, got {self.split!r}")
        if not (isinstance(self.seeds, int) and self.seeds >= 1):
            raise ConfigError(f"seeds must be a positive integer, got {self.seeds!r}")
        if not 0 < self.test_size < 1:
            raise ConfigError(f"test_size must be in (0, 1), got {self.test_size}")


def make_estimator(
    spec: str, *, seed: int | None = None, quick: bool = False, device: str = "auto"
):
    """Build the estimator a spec names, with ``random_state``/``quick``/``device`` set
    where the estimator has such a parameter."""
    name, params = parse_spec(spec)
    est = MODELS.create(name, **params)
    have = est.get_params(deep=False)
    extra: dict[str, Any] = {}
    if seed is not None and "random_state" in have and "random_state" not in params:
        extra["random_state"] = seed
    if quick and "quick" in have and "quick" not in params:
        extra["quick"] = True
    if "device" in have and "device" not in params:
        extra["device"] = device
    if extra:
        est.set_params(**extra)
    return est


def _splits(ds, cfg: BenchConfig) -> list[tuple[np.ndarray, np.ndarray]]:
    from assemblykit.data._splits import group_splits, official_split, stratified_splits

    if cfg.split == "archive":
        if ds.split is None:
            raise DataError(
                f"dataset {cfg.dataset!r} has no official train/test split; "
                "use --split stratified or --split group"
            )
        return [official_split(ds)] * cfg.seeds
    if ds.y is None:
        raise DataError(f"dataset {cfg.dataset!r} has no class labels to classify")
    if cfg.split == "stratified":
        return list(
            stratified_splits(ds.y, n_splits=cfg.seeds, test_size=cfg.test_size, random_state=0)
        )
    if ds.groups is None:
        raise DataError(
            f"dataset {cfg.dataset!r} has no groups; --split group needs Dataset.groups"
        )
    return list(
        group_splits(ds.groups, ds.y, n_splits=cfg.seeds, test_size=cfg.test_size, random_state=0)
    )


def _load(cfg: BenchConfig):
    from assemblykit.data import load, znormalise_series

    if not Path(cfg.dataset).exists():  # an archive name: its reader pads and normalises
        return load(cfg.dataset, znormalise=cfg.znormalise, length_policy=cfg.length_policy)
    ds = load(cfg.dataset)
    if cfg.znormalise:
        ds = dataclasses.replace(ds, X=znormalise_series(ds.X))
    return ds


def _loss(est, X: np.ndarray, y: np.ndarray) -> float | None:
    """The model's own criterion where it has one (networks), else log-loss of its
    probabilities (clipped at 1e-7), else None."""
    if hasattr(est, "loss"):
        return float(est.loss(X, y))
    if hasattr(est, "predict_proba"):
        from sklearn.metrics import log_loss

        p = np.clip(est.predict_proba(X), 1e-7, 1.0)
        p /= p.sum(axis=1, keepdims=True)
        return float(log_loss(y, p, labels=np.arange(p.shape[1])))
    return None


def fit_and_score(
    spec: str, ds, train: np.ndarray, test: np.ndarray, *, seed: int, cfg: BenchConfig
):
    """One fit: returns the result row and the fitted estimator."""
    from assemblykit.evaluate import classification_metrics

    est = make_estimator(spec, seed=seed, quick=cfg.quick, device=cfg.device)
    Xtr, ytr, Xte, yte = ds.X[train], ds.y[train], ds.X[test], ds.y[test]
    t0 = time.perf_counter()
    est.fit(Xtr, ytr)
    fit_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    pred = np.asarray(est.predict(Xte))
    predict_s = time.perf_counter() - t0
    pred_tr = np.asarray(est.predict(Xtr))
    test_m = classification_metrics(yte, pred, ds.n_classes)
    train_m = classification_metrics(ytr, pred_tr, ds.n_classes)
    row = {
        "spec": spec,
        "seed": seed,
        "n_train": len(train),
        "n_test": len(test),
        "test_accuracy": test_m["accuracy"],
        "train_accuracy": train_m["accuracy"],
        "mean_class_accuracy": test_m["mean_class_accuracy"],
        "class_accuracy_std": test_m["class_accuracy_std"],
        "macro_f1": test_m["macro_f1"],
        "test_loss": _loss(est, Xte, yte),
        "train_loss": _loss(est, Xtr, ytr),
        "fit_seconds": fit_s,
        "predict_seconds": predict_s,
        "per_class_accuracy": test_m["per_class_accuracy"],
        "precision": test_m["precision"],
        "recall": test_m["recall"],
        "f1": test_m["f1"],
        "confusion_matrix": test_m["confusion_matrix"],
    }
    return row, est


def summarise(rows: list[dict[str, Any]], specs: list[str], n_classes: int) -> list[dict[str, Any]]:
    """Per-model means and 95% CIs over seeds, in spec order."""
    from assemblykit.evaluate import mean_ci

    out = []
    for spec in specs:
        mine = [r for r in rows if r["spec"] == spec]
        if not mine:
            continue
        entry: dict[str, Any] = {"spec": spec, "n_seeds": len(mine)}
        for key in _SCORES:
            vals = [r[key] for r in mine if r[key] is not None]
            bounds = (0.0, 1.0) if key in _UNIT_INTERVAL else None
            m, ci = mean_ci(vals, bounds=bounds) if vals else (None, None)
            entry[key] = m
            entry[f"{key}_ci95"] = ci
            entry[f"{key}_per_seed"] = vals
        per_class = np.array([r["per_class_accuracy"] for r in mine], dtype=float)
        entry["per_class_accuracy"] = np.nanmean(per_class, axis=0).tolist()
        for key in ("precision", "recall", "f1"):
            entry[key] = np.nanmean(np.array([r[key] for r in mine], dtype=float), axis=0).tolist()
        entry["confusion_matrix"] = np.sum([r["confusion_matrix"] for r in mine], axis=0).tolist()
        out.append(entry)
    return out


def pairwise_tests(rows: list[dict[str, Any]], specs: list[str]) -> list[dict[str, Any]]:
    from assemblykit.evaluate import paired_test

    out = []
    for a, b in itertools.combinations(specs, 2):
        ra = {r["seed"]: r["test_accuracy"] for r in rows if r["spec"] == a}
        rb = {r["seed"]: r["test_accuracy"] for r in rows if r["spec"] == b}
        seeds = sorted(set(ra) & set(rb))
        res = paired_test([ra[s] for s in seeds], [rb[s] for s in seeds])
        out.append({"a": a, "b": b, **res})
    return out


def run_bench(
    cfg: BenchConfig, *, progress: bool = True, run_dir: str | Path | None = None
) -> dict[str, Any]:
    """Run the comparison ``cfg`` describes; returns the JSON document also saved as
    ``metrics.json`` in the run directory (whose path is under the ``run_dir`` key)."""
    from assemblykit.evaluate import make_run_dir

    if cfg.protocol != "standard":
        from assemblykit.tasks.peg import run_peg_bench

        return run_peg_bench(cfg, progress=progress, run_dir=run_dir)
    ds = _load(cfg)
    if ds.y is None:
        raise DataError(f"dataset {cfg.dataset!r} has no class labels; bench compares classifiers")
    splits = _splits(ds, cfg)
    name = ds.meta.get("name") or Path(cfg.dataset).stem
    run = Path(run_dir) if run_dir else make_run_dir(cfg.out, name)
    run.mkdir(parents=True, exist_ok=True)
    cfg.to_toml(run / "config.toml")

    rows: list[dict[str, Any]] = []
    histories: dict[str, list[dict[str, Any]]] = {}
    jobs = [(spec, seed) for spec in cfg.models for seed in range(cfg.seeds)]
    with _progress(progress) as bar:
        task = bar.add_task("bench", total=len(jobs)) if bar else None
        for spec, seed in jobs:
            if bar:
                bar.update(task, description=f"{spec} seed {seed}")
            train, test = splits[seed]
            row, est = fit_and_score(spec, ds, train, test, seed=seed, cfg=cfg)
            rows.append(row)
            if seed == 0 and getattr(est, "history_", None):
                histories[spec] = est.history_
            write_csv(run / "results.csv", rows)
            if bar:
                bar.advance(task)

    models = summarise(rows, cfg.models, ds.n_classes)
    doc = json_safe(
        {
            "dataset": cfg.dataset,
            "dataset_info": {**ds.describe(), "class_names": list(ds.class_names)},
            "split": cfg.split,
            "seeds": cfg.seeds,
            "quick": cfg.quick,
            "models": models,
            "paired_tests": pairwise_tests(rows, cfg.models),
            "paired_test_note": (
                "per-seed test accuracies; Wilcoxon signed-rank for n >= 6 seeds, paired t-test below"
            ),
            "run_dir": str(run),
        }
    )
    write_json(run / "metrics.json", doc)
    if cfg.figures:
        write_bench_report(run, doc, ds, histories, cfg)
    return doc


def write_bench_report(run: Path, doc: dict[str, Any], ds, histories, cfg: BenchConfig) -> None:
    from assemblykit.evaluate import Report
    from assemblykit.evaluate._plots import plot_accuracy_ci, plot_confusion, plot_learning_curves

    models = doc["models"]
    rep = Report(
        f"bench: {cfg.dataset} ({cfg.split} split, {cfg.seeds} seeds{', quick' if cfg.quick else ''})"
    )
    info = doc["dataset_info"]
    rep.text(
        f"Dataset {cfg.dataset}: {info['n']} samples, {info['channels']} channel(s), length "
        f"{info['length']}, classes {info['class_names']}."
    )
    rep.heading("Comparison (seed 000 Table 14 columns)")
    rep.table(
        [
            "model",
            "train acc",
            "test acc",
            "test acc 95% CI",
            "train loss",
            "test loss",
            "mean class acc",
            "class acc std",
            "macro F1",
            "fit s",
            "predict s",
        ],
        [
            [
                m["spec"],
                m["train_accuracy"],
                m["test_accuracy"],
                m["test_accuracy_ci95"],
                m["train_loss"],
                m["test_loss"],
                m["mean_class_accuracy"],
                m["class_accuracy_std"],
                m["macro_f1"],
                m["fit_seconds"],
                m["predict_seconds"],
            ]
            for m in models
        ],
        caption="means over seeds; CI: Student t, 95%",
    )
    rep.figure(
        plot_accuracy_ci(models, run / "accuracy_ci.png", title=cfg.dataset),
        "test accuracy per model with 95% CI",
    )
    rep.heading("Per-class precision / recall / F1 (seed 004 Table 4)")
    rows = []
    for m in models:
        for c, cname in enumerate(ds.class_names):
            rows.append([m["spec"], cname, m["precision"][c], m["recall"][c], m["f1"][c]])
    rep.table(["model", "class", "precision", "recall", "F1"], rows)
    rep.heading("Paired tests between models")
    rep.text(doc["paired_test_note"])
    rep.table(
        ["model A", "model B", "test", "mean diff", "p-value"],
        [
            [t["a"], t["b"], t["test"], t["mean_difference"], t["p_value"]]
            for t in doc["paired_tests"]
        ],
    )
    rep.heading("Confusion matrices (summed over seeds)")
    for i, m in enumerate(models):
        p = plot_confusion(
            np.array(m["confusion_matrix"]),
            ds.class_names,
            run / f"confusion_{i:02d}.png",
            title=m["spec"],
        )
        rep.figure(p, f"confusion matrix: {m['spec']}")
    lc = plot_learning_curves(histories, run / "learning_curves.png")
    if lc is not None:
        rep.heading("Learning curves (seed 0)")
        rep.figure(lc, "training and validation loss/accuracy per epoch")
    gallery = _encoding_gallery(run, ds, cfg)
    if gallery is not None:
        rep.heading("Encoded images per class")
        rep.figure(gallery, "example series and their encodings, one row per class")
    rep.write(run)


def _encoding_gallery(run: Path, ds, cfg: BenchConfig) -> Path | None:
    names = []
    for spec in cfg.models:
        name, _ = parse_spec(spec)
        enc = name.split("-")[0]
        if name.endswith("-cnn") and enc not in names:
            names.append(enc)
    if not names:
        return None
    from assemblykit.encode.gallery import draw_gallery

    return draw_gallery(ds.X, ds.y, ds.class_names, names, run / "encodings.png")


class _NoBar:
    def __enter__(self):
        return None

    def __exit__(self, *exc):
        return False


def _progress(enabled: bool):
    if not enabled:
        return _NoBar()
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    # stderr, so that ``--json`` output on stdout stays one clean document
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=Console(stderr=True),
        transient=False,
    )


def bench_json(doc: dict[str, Any]) -> str:
    """The JSON document printed by ``bench --json`` (same as metrics.json)."""
    return json.dumps(doc, indent=2)

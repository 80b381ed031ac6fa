"""``assemblykit bench``: fit and score models on one dataset over repeated seeds.

For each model spec and seed the model is fitted on the training part and scored on the
test part; one row per fit goes to ``results.csv`` as soon as the fit ends, and its
result to the run's journal (:class:`assemblykit._resume.Journal`, ``journal.jsonl``).
SIGINT/SIGTERM stops after the fit in progress (exit code 130 / 143); running the same
command again finds that unfinished run under ``out`` (or the ``run_dir`` given), skips
the finished fits and ends with the same metrics as an uninterrupted run (timings apart).
This covers the ``standard`` protocol (classifiers and regressors). Over seeds every score gets its mean and 95%
Student-t interval; every pair of models gets a paired test on their per-seed test
accuracies (:func:`assemblykit.evaluate.paired_test`).

Protocols: ``standard`` (below), ``teach`` (seed 004's augment-then-split beside the
group-aware split on a ``teach record`` folder; :func:`assemblykit.teach.protocol.
run_teach_bench`, also ``assemblykit teach bench`` with its presets) or the peg protocols of
seed 001 (``peg-ablation``,
``peg-generalisation``; :func:`assemblykit.tasks.peg.run_peg_bench`), which score
regressors by MAE and classifiers by accuracy on windows of the peg collection.

Splits: ``archive`` uses the dataset's official train/test split for every seed (only the
model's randomness changes); ``stratified`` draws one stratified split per seed;
``group`` draws one group-aware split per seed (samples sharing ``Dataset.groups`` never
straddle train and test).

Regressors (seed 003 Tables 1–2, seed 001's position error). When every spec is a
regressor (``MODELS`` tag ``kind="regressor"``) the dataset's ``targets`` are fitted instead
of its labels (a mix of classifiers and regressors is a :class:`ConfigError`). Per seed and
target axis the test scores are the mean, max and min absolute error (seed 003 Eq. 12–14)
and the RMSE, in the targets' own scale and, where the dataset states one
(``meta["target_scale"]`` of mpcc data, :func:`assemblykit.sim.mpcc.offsets_mm`), in mm;
beside them the parameter count and the response time (median milliseconds of ``predict``
on one sample after warm-up calls, seed 003 Table 2). Paired tests compare models on their
per-seed MAE averaged over the axes. Splits: ``archive``, ``group`` (by ``Dataset.groups``,
no labels needed) and ``random`` (a plain shuffle per seed, regressors only).

Inputs. A model tagged ``input="images"`` (the Siamese aligners) gets ``Dataset.images``,
without the channels that ``meta["image_layout"]`` names ``*_mask`` (the segmentation
labels mpcc data may carry); every other model gets ``Dataset.X``. With ``sequences=True``
the samples sharing a ``Dataset.groups`` id are passed as one sequence (``sequence_ids``) to
estimators whose ``fit``/``predict`` take that keyword (:class:`DSNNRegressor`'s LSTM then
runs over them in array order). It is off by default: the groups of mpcc data are episodes,
i.e. independent random deviations from one reference, not successive alignment steps.
"""

from __future__ import annotations

import dataclasses
import inspect
import itertools
import json
import math
import time
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from assemblykit._io import json_safe, write_csv, write_json
from assemblykit.config import Config
from assemblykit.errors import ConfigError, DataError, FormatError
from assemblykit.registry import MODELS, parse_spec

SPLITS = ("archive", "stratified", "group", "random")
CLASSIFIER_SPLITS = ("archive", "stratified", "group")
PROTOCOLS = ("standard", "teach", "peg-ablation", "peg-generalisation")
REGRESSOR_SPLITS = ("archive", "group", "random")
#: Response time (seed 003 Table 2): median of this many one-sample predictions ...
RESPONSE_REPEATS = 20
#: ... after this many warm-up calls (lazy initialisation, caches, cuDNN autotuning).
RESPONSE_WARMUP = 3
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
    """What ``bench`` compares, on which data, under which protocol.

    ``split`` is one of :data:`CLASSIFIER_SPLITS` for classifiers and of
    :data:`REGRESSOR_SPLITS` for regressors; ``test_size`` is the test fraction of the drawn
    splits (0.1 gives seed 003's 7:2:1 with train + validation = 90 %, the validation part
    being the estimator's own ``valid_fraction``: the default 0.2 makes it 72:18:10, 0.2222
    makes it 7:2:1 exactly); ``sequences`` passes ``Dataset.groups`` as
    ``sequence_ids`` to regressors that take it (see the module docstring).
    """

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
    sequences: bool = False

    def __post_init__(self) -> None:
        if not self.models:
            raise ConfigError("bench needs at least one --model")
        if self.protocol not in PROTOCOLS:
            raise ConfigError(f"protocol must be one of {PROTOCOLS}, got {self.protocol!r}")
        if self.moved and self.protocol != "peg-generalisation":
            raise ConfigError("--moved datasets are used by --protocol peg-generalisation only")
        for spec in self.models:
            parse_spec(spec)
        if self.split not in SPLITS:
            raise ConfigError(f"split must be one of {SPLITS}, got {self.split!r}")
        if self.split == "random" and self.protocol == "standard":
            if model_kind(self.models) == "classifier":
                raise ConfigError(
                    f"split must be one of {CLASSIFIER_SPLITS} for classifiers, got 'random' "
                    "(a plain shuffle is offered to regressors only; use 'stratified')"
                )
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


def model_kind(specs: list[str]) -> str:
    """``"classifier"`` or ``"regressor"``: the ``kind`` tag shared by every spec.

    Raises
    ------
    ConfigError
        The specs mix kinds, or one has a kind ``bench`` cannot score.
    UnknownNameError
        A spec names no registered model.
    """
    kinds = {spec: MODELS.get(parse_spec(spec)[0]).tags.get("kind") for spec in specs}
    found = set(kinds.values())
    if len(found) == 1 and found <= {"classifier", "regressor"}:
        return found.pop()
    by_kind = ", ".join(f"{s!r} ({k})" for s, k in kinds.items())
    raise ConfigError(
        "bench compares classifiers with classifiers or regressors with regressors; "
        f"got {by_kind}: run one bench per kind"
    )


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


def pairwise_tests(
    rows: list[dict[str, Any]], specs: list[str], key: str = "test_accuracy"
) -> list[dict[str, Any]]:
    """Paired test of every pair of models on their per-seed ``key`` scores."""
    from assemblykit.evaluate import paired_test

    out = []
    for a, b in itertools.combinations(specs, 2):
        ra = {r["seed"]: r[key] for r in rows if r["spec"] == a}
        rb = {r["seed"]: r[key] for r in rows if r["spec"] == b}
        seeds = sorted(set(ra) & set(rb))
        res = paired_test([ra[s] for s in seeds], [rb[s] for s in seeds])
        out.append({"a": a, "b": b, **res})
    return out


def run_key(
    cfg: Config, drop: tuple[str, ...] = ("out", "figures"), *, legacy: bool = False
) -> str:
    """The journal key of a run: its configuration (without where it is written) and a
    SHA-256 of its dataset. For an assemblykit HDF5 dataset that is the digest of its
    content (:func:`~assemblykit.data.dataset_digest`: header and sample values, not the
    HDF5 encoding); for any other file its bytes, and for a folder (teaching CSVs) every
    file's bytes under it with its relative name. A changed dataset is a new run; the same
    samples at the same path resume it whenever and by whatever h5py they were written, so
    a dataset that ``simulate`` regenerates from the same config and seed (the same samples
    whatever the worker count, under the same MuJoCo) continues a run kept from another
    machine (``--resume RUN_DIR``). Keyed by file bytes, a newer h5py / HDF5 build alone
    made such a regeneration a new run (session 15: h5py 3.12-3.16 write the same caec
    samples to five byte streams). An archive name is keyed by the name (the shipped archives do not change
    under a release).

    ``legacy=True`` gives the key of the file-bytes scheme (before session 15) for every
    dataset: :func:`open_run` and :func:`reuse_fits` rekey a journal that still holds it
    (the same bytes are the same content)."""
    from assemblykit._resume import config_key, content_digest
    from assemblykit.data import dataset_digest

    d = {k: v for k, v in cfg.to_dict().items() if k not in drop}
    path = Path(str(getattr(cfg, "dataset", "")))
    if path.is_file() and legacy:
        d["dataset_sha256"] = content_digest(path, data=True)
    elif path.is_file():
        try:
            d["dataset_content_sha256"] = dataset_digest(path)
        except FormatError:  # not an assemblykit dataset: its loader says what it is
            d["dataset_sha256"] = content_digest(path, data=True)
    elif path.is_dir() and str(path) not in ("", "."):
        d["dataset_sha256"] = content_digest(path, data=True)
    return config_key(d)


def open_run(
    cfg: Config,
    name: str,
    run_dir: str | Path | None,
    *,
    total: int,
    what="fits",
    drop: tuple[str, ...] = ("out", "figures"),
    extra: dict[str, Any] | None = None,
):
    """``(run directory, Journal)`` of a run: ``run_dir`` when given (resumed if it holds
    an unfinished journal of the same configuration), else the newest unfinished run of
    this configuration under ``cfg.out`` (an interrupted run: resumed), else a new
    timestamped one. ``drop`` names config fields that do not change the results (they
    stay out of the journal key); ``extra`` adds inputs that are not in the config."""
    import sys

    from assemblykit._resume import (
        Journal,
        config_key,
        find_unfinished,
        read_journal_key,
        rekey_journal,
    )
    from assemblykit.evaluate import make_run_dir

    def keyed(legacy: bool = False) -> str:
        k = run_key(cfg, drop, legacy=legacy)
        return config_key({"config": k, **extra}) if extra else k

    def holds_other_key(run: Path) -> bool:
        try:
            return read_journal_key(run) != key
        except FormatError:  # no journal there yet, or one that Journal refuses below
            return False

    key = keyed()
    run = Path(run_dir) if run_dir else find_unfinished(cfg.out, key)
    if run is None or holds_other_key(run):
        # perhaps a run keyed by the dataset's bytes (before session 15): hash them only now
        legacy = keyed(legacy=True)
        run = run or find_unfinished(cfg.out, legacy)
        if run is not None and rekey_journal(run, legacy, key):
            print(f"{run}: journal rekeyed from the dataset's bytes to its content", file=sys.stderr)  # fmt: skip
    if run is None:
        run = make_run_dir(cfg.out, name)
    journal = Journal(run, key=key, total=total, what=what)
    if len(journal) and not journal.complete:
        print(
            f"resuming {run}: {len(journal)} of {total} {what} done before",
            file=sys.stderr,
            flush=True,
        )
    return run, journal


#: BenchConfig fields that may differ between runs whose fits are the same fits: which
#: models and how many seeds a run has, and where it is written.
_REUSE_FREE = ("models", "seeds", "out", "figures")


def reuse_fits(
    cfg: BenchConfig,
    journal,
    sources: list[str | Path] | None,
    jobs: list[tuple[str, int]],
    splits: list[tuple[np.ndarray, np.ndarray]],
    split_fn,
    ds,
) -> dict[str, str]:
    """Copy into ``journal`` the fits of other run directories (``bench --reuse RUN_DIR``)
    that are the same fits as this run's: the same spec and seed, on the same dataset (the
    source journal's key is recomputed on this run's dataset and must match: :func:`run_key`), with
    every other setting equal (only :data:`_REUSE_FREE` may differ) and the same train and
    test indices for that seed (``split_fn(ds, source_config)``). Two tables that share a
    model (seed 002's Tables 1 and 2 both hold the proposed model) then fit it once.
    Returns ``{unit id: source run}`` of the fits copied; a source that is not such a run
    is a :class:`ConfigError` naming what differs."""
    from assemblykit._resume import JOURNAL_NAME, Journal, read_journal_key, rekey_journal

    reused: dict[str, str] = {}
    mine = {k: v for k, v in cfg.to_dict().items() if k not in _REUSE_FREE}
    for src in sources or []:
        src = Path(src)
        if not (src / "config.toml").is_file() or not (src / JOURNAL_NAME).is_file():
            raise ConfigError(f"--reuse {src}: not a bench run directory (config.toml and {JOURNAL_NAME} needed)")  # fmt: skip
        try:
            other = BenchConfig.from_toml(src / "config.toml")
        except ConfigError as exc:
            raise ConfigError(f"--reuse {src}: {exc}") from None
        other = dataclasses.replace(other, dataset=cfg.dataset)
        theirs = {k: v for k, v in other.to_dict().items() if k not in _REUSE_FREE}
        differ = sorted(k for k in set(mine) | set(theirs) if mine.get(k) != theirs.get(k))
        if differ:
            raise ConfigError(
                f"--reuse {src}: its fits are not this run's; settings differ: "
                + ", ".join(f"{k} {theirs.get(k)!r} there, {mine.get(k)!r} here" for k in differ)
            )
        key, want = read_journal_key(src), run_key(other)
        # a journal keyed by the dataset's bytes (before session 15): same bytes, same content
        if key != want:
            legacy = run_key(other, legacy=True)
            if key == legacy and rekey_journal(src, legacy, want):
                key = want
        if key != want:
            raise ConfigError(
                f"--reuse {src}: its journal was written on other dataset content than "
                f"{cfg.dataset!r} (or its config.toml was edited since)"
            )
        done = Journal(src, key=key).done()
        their_splits = split_fn(ds, other)
        for spec, seed in jobs:
            uid = f"{spec} seed {seed}"
            if uid in journal or uid not in done or seed >= len(their_splits):
                continue
            if not all(
                np.array_equal(a, b) for a, b in zip(splits[seed], their_splits[seed], strict=True)
            ):
                continue  # the same seed on another split: not the same fit
            journal.record(uid, {**done[uid], "reused_from": str(src)})
            reused[uid] = str(src)
    return reused


def reused_from(journal) -> dict[str, str]:
    """``{unit id: source run}`` of the journal's fits copied by :func:`reuse_fits`."""
    return {
        uid: rec["reused_from"]
        for uid, rec in journal.done().items()
        if isinstance(rec, dict) and rec.get("reused_from")
    }


def _history(est) -> list[dict[str, Any]] | None:
    """The estimator's epoch history if the journal can keep it (JSON with arrays)."""
    history = getattr(est, "history_", None)
    if not history:
        return None
    from assemblykit._resume import config_key

    try:
        config_key(list(history))  # encodable?
    except (TypeError, ValueError):
        return None
    return [dict(h) for h in history]


_WORKER_DATA: dict[str, Any] = {}


def _fit_job(p: dict[str, Any]) -> dict[str, Any]:
    """One ``(spec, seed)`` fit in a worker process (top level: picklable); returns the
    record the sequential loop journals for it."""
    import torch

    from assemblykit._resume import config_key

    cfg = BenchConfig.from_dict(p["config"])
    key = config_key({k: v for k, v in p["config"].items() if k != "models"})
    if key not in _WORKER_DATA:  # each worker loads the dataset once
        _WORKER_DATA.clear()
        _WORKER_DATA[key] = _load(cfg)
    ds = _WORKER_DATA[key]
    torch.set_num_threads(p["threads"])
    spec, seed = p["spec"], p["seed"]
    train, test = np.asarray(p["train"]), np.asarray(p["test"])
    if p["task"] == "regression":
        row, est, pred = fit_and_score_regression(spec, ds, train, test, seed=seed, cfg=cfg)
        first = seed == 0
        return {"row": row, "pred": pred if first else None,
                "history": _history(est) if first else None}  # fmt: skip
    row, est = fit_and_score(spec, ds, train, test, seed=seed, cfg=cfg)
    return {"row": row, "history": _history(est) if seed == 0 else None}


def _parallel_fits(cfg, task: str, jobs, splits, journal, workers: int, progress: bool) -> None:
    """Run the fits the journal lacks in ``workers`` processes (each with ``CPUs //
    workers`` torch threads), journalling each as it finishes; the sequential loop then
    reads them all from the journal."""
    from assemblykit.sim.record import available_cpus, run_episodes

    threads = max(1, available_cpus() // workers)
    params = [
        {"config": cfg.to_dict(), "task": task, "spec": spec, "seed": seed,
         "train": splits[seed][0], "test": splits[seed][1], "threads": threads}
        for spec, seed in jobs
    ]  # fmt: skip
    run_episodes(
        _fit_job,
        params,
        keys=[f"{spec} seed {seed}" for spec, seed in jobs],
        workers=workers,
        progress=progress,
        description="bench",
        journal=journal,
        keep_results=False,
    )


def run_bench(
    cfg: BenchConfig,
    *,
    progress: bool = True,
    run_dir: str | Path | None = None,
    workers: int | str | None = 1,
    reuse: list[str | Path] | None = None,
) -> dict[str, Any]:
    """Run the comparison ``cfg`` describes; returns the JSON document also saved as
    ``metrics.json`` in the run directory (whose path is under the ``run_dir`` key).

    ``workers`` > 1 (standard protocol) fits that many ``(model, seed)`` jobs at once in
    spawned processes, each on ``CPUs // workers`` torch threads: on 2 CPU cores two
    one-thread fits of the caec CPU hvdssn took 15-18 min side by side where one
    two-thread fit took 15.5-17 alone (about 1.8 times the fits per hour). The scores are the same as in this process at that thread count (torch's
    float sums depend on it, not on the process); 1 (the default) fits here, sequentially.

    ``reuse`` names other run directories whose fits of the same (spec, seed) on the same
    data, split and settings are copied instead of refitted (:func:`reuse_fits`); the
    document lists them under ``reused_fits``. Standard protocol only.
    """
    from assemblykit.sim.record import resolve_workers

    n_workers = resolve_workers(workers)

    if reuse and cfg.protocol != "standard":
        raise ConfigError(f"--reuse is offered for the standard protocol only, not {cfg.protocol!r}")  # fmt: skip
    if cfg.protocol == "teach":
        from assemblykit.teach.protocol import TeachBenchConfig, run_teach_bench

        teach = TeachBenchConfig(
            data=cfg.dataset, models=list(cfg.models), seeds=cfg.seeds, quick=cfg.quick,
            device=cfg.device, out=cfg.out, figures=cfg.figures,
        )  # fmt: skip
        return run_teach_bench(teach, progress=progress, run_dir=run_dir)
    if cfg.protocol != "standard":
        from assemblykit.tasks.peg import run_peg_bench

        return run_peg_bench(cfg, progress=progress, run_dir=run_dir)
    kind = model_kind(cfg.models)
    ds = _load(cfg)
    if kind == "regressor":
        return run_regression_bench(
            cfg, ds, progress=progress, run_dir=run_dir, workers=n_workers, reuse=reuse
        )
    if ds.y is None:
        raise DataError(
            f"dataset {cfg.dataset!r} has no class labels; bench compares classifiers on labels "
            "(regressors on targets)"
        )
    splits = _splits(ds, cfg)
    name = ds.meta.get("name") or Path(cfg.dataset).stem
    jobs = [(spec, seed) for spec in cfg.models for seed in range(cfg.seeds)]
    run, journal = open_run(cfg, name, run_dir, total=len(jobs))
    cfg.to_toml(run / "config.toml")
    reuse_fits(cfg, journal, reuse, jobs, splits, _splits, ds)

    rows: list[dict[str, Any]] = []
    histories: dict[str, list[dict[str, Any]]] = {}
    with journal.interruptible(late="complete"):  # to the last output written
        if n_workers > 1:
            _parallel_fits(cfg, "classification", jobs, splits, journal, n_workers, progress)
        with _progress(progress) as bar:
            task = bar.add_task("bench", total=len(jobs), completed=len(journal)) if bar else None
            for spec, seed in jobs:
                uid = f"{spec} seed {seed}"
                if uid in journal:  # finished before an interruption: kept, not refitted
                    rec = journal.get(uid)
                    rows.append(rec["row"])
                    if rec.get("history"):
                        histories[spec] = rec["history"]
                    continue
                if bar:
                    bar.update(task, description=f"{spec} seed {seed}")
                train, test = splits[seed]
                row, est = fit_and_score(spec, ds, train, test, seed=seed, cfg=cfg)
                rows.append(row)
                history = _history(est) if seed == 0 else None
                if history:
                    histories[spec] = history
                write_csv(run / "results.csv", rows)
                if bar:
                    bar.advance(task)
                journal.record(uid, {"row": row, "history": history})  # may stop here
            write_csv(run / "results.csv", rows)

        models = summarise(rows, cfg.models, ds.n_classes)
        doc = json_safe(
            {
                "task": "classification",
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
                "reused_fits": reused_from(journal),
                "run_dir": str(run),
            }
        )
        write_json(run / "metrics.json", doc)
        if cfg.figures:
            write_bench_report(run, doc, ds, histories, cfg)
        journal.finish()
    return doc


def _reused_text(rep, doc: dict[str, Any]) -> None:
    """Say which fits the report holds from another run (``bench --reuse``)."""
    by_src: dict[str, list[str]] = {}
    for uid, src in (doc.get("reused_fits") or {}).items():
        by_src.setdefault(src, []).append(uid)
    for src, uids in by_src.items():
        rep.text(f"Fits copied from the run {src} (the same data, split and settings): {', '.join(uids)}.")  # fmt: skip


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
    _reused_text(rep, doc)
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


# ---- regressors (seed 003 Tables 1-2) --------------------------------------------------------

# Scores per target axis (seed 003 Eq. 12-14 and the RMSE), named ``<score>_<axis>[_mm]``.
_AXIS_SCORES = ("mae", "max_abs_error", "min_abs_error", "rmse")
_REGRESSION_EXTRA = (
    "mean_mae",
    "mean_euclidean_error",
    "train_mean_mae",
    "fit_seconds",
    "predict_seconds",
    "response_ms",
    "n_parameters",
)


def model_input(spec: str, ds) -> np.ndarray:
    """What a model sees of ``ds``: the images for models tagged ``input="images"`` (mask
    channels named ``*_mask`` in ``meta["image_layout"]`` left out), else ``ds.X``."""
    return _input_taker(spec, ds)(None)


def _input_taker(spec: str, ds):
    """``take(idx)``: the model's input rows ``idx`` (None: all) in one copy at most, so
    that dropping mask channels of a large image set never copies it whole twice."""
    if MODELS.get(parse_spec(spec)[0]).tags.get("input") != "images":
        return lambda idx: ds.X if idx is None else ds.X[idx]
    if ds.images is None:
        raise DataError(f"model {spec!r} reads images, but the dataset has no Dataset.images")
    images = ds.images
    layout = ds.meta.get("image_layout")
    keep = None
    if isinstance(layout, list) and len(layout) == images.shape[1]:
        rgb = [i for i, name in enumerate(layout) if not str(name).endswith("_mask")]
        keep = np.asarray(rgb) if len(rgb) < len(layout) else None
    if keep is None:
        return lambda idx: images if idx is None else images[idx]
    return lambda idx: images[:, keep] if idx is None else images[np.ix_(idx, keep)]


def physical_targets(ds) -> tuple[np.ndarray, Any, str] | None:
    """``(true targets in mm, pred -> mm, "mm")`` for datasets whose targets are scaled
    (mpcc: ``meta["target_scale"]``), else None (the targets are in their own units)."""
    scale = ds.meta.get("target_scale")
    if not isinstance(scale, dict) or "max_offset_mm" not in scale:
        return None
    from assemblykit.sim.mpcc import offsets_mm, unscale_targets

    m = float(scale["max_offset_mm"])
    return offsets_mm(ds), (lambda pred: unscale_targets(pred, m)), "mm"


def target_axes(ds) -> list[str]:
    """Names of the target columns (``t0, t1, ...`` where the dataset names none)."""
    d = ds.targets.shape[1] if ds.targets.ndim == 2 else 1
    names = list(ds.target_names or ())
    return names if len(names) == d else [f"t{i}" for i in range(d)]


def regression_splits(ds, cfg: BenchConfig) -> list[tuple[np.ndarray, np.ndarray]]:
    """One (train, test) pair per seed for the regression path (no labels needed)."""
    from assemblykit.data._splits import group_splits, official_split, train_val_test_split

    if cfg.split not in REGRESSOR_SPLITS:
        raise ConfigError(
            f"split must be one of {REGRESSOR_SPLITS} for regressors, got {cfg.split!r} "
            "(stratified splits need class labels)"
        )
    if cfg.split == "archive":
        if ds.split is None:
            raise DataError(
                f"dataset {cfg.dataset!r} has no official train/test split; "
                "use --split group or --split random"
            )
        return [official_split(ds)] * cfg.seeds
    if cfg.split == "random":
        ts = cfg.test_size
        return [
            (tr, te)
            for tr, _, te in (
                train_val_test_split(len(ds), (1 - ts, 0, ts), random_state=seed)
                for seed in range(cfg.seeds)
            )
        ]
    if ds.groups is None:
        raise DataError(
            f"dataset {cfg.dataset!r} has no groups; --split group needs Dataset.groups"
        )
    return list(
        group_splits(ds.groups, n_splits=cfg.seeds, test_size=cfg.test_size, random_state=0)
    )


def _takes(method, name: str) -> bool:
    try:
        return name in inspect.signature(method).parameters
    except (TypeError, ValueError):
        return False


def n_parameters(est) -> int | None:
    """Trainable parameters of a fitted torch model (its ``n_parameters()`` where it has
    one, else the numel of ``net_.module_``); None for models without a network."""
    if callable(getattr(est, "n_parameters", None)):
        return int(est.n_parameters())
    module = getattr(getattr(est, "net_", None), "module_", None)
    if module is None or not hasattr(module, "parameters"):
        return None
    return int(sum(p.numel() for p in module.parameters() if p.requires_grad))


def response_time_ms(
    est, x1: np.ndarray, *, repeats: int = RESPONSE_REPEATS, warmup: int = RESPONSE_WARMUP
) -> float:
    """Median wall time [ms] of ``est.predict`` on the one sample ``x1`` (shape (1, ...)),
    after ``warmup`` untimed calls (seed 003 Table 2 "Response")."""
    times = []
    for i in range(warmup + repeats):
        t0 = time.perf_counter()
        est.predict(x1)  # returns numpy: a GPU model has synchronised when this returns
        if i >= warmup:
            times.append(1e3 * (time.perf_counter() - t0))
    return float(np.median(times))


def _axis_scores(
    row: dict[str, Any], y_true: np.ndarray, y_pred: np.ndarray, axes: list[str], suffix: str
) -> None:
    from assemblykit.evaluate import regression_metrics

    m = regression_metrics(y_true.reshape(len(y_true), -1), y_pred.reshape(len(y_pred), -1))
    for score in _AXIS_SCORES:
        for a, v in zip(axes, m[score], strict=True):
            row[f"{score}_{a}{suffix}"] = v
    row[f"mean_mae{suffix}"] = float(np.mean(m["mae"]))
    row[f"mean_euclidean_error{suffix}"] = m["mean_euclidean_error"]


def fit_and_score_regression(
    spec: str, ds, train: np.ndarray, test: np.ndarray, *, seed: int, cfg: BenchConfig
):
    """One regression fit: returns ``(row, estimator, test predictions)``; predictions are
    ``(n_test, d)`` in the targets' scale."""
    est = make_estimator(spec, seed=seed, quick=cfg.quick, device=cfg.device)
    take = _input_taker(spec, ds)
    Y = np.asarray(ds.targets, dtype=np.float32)
    Y = Y.reshape(len(Y), -1)
    axes = target_axes(ds)
    seq = cfg.sequences and ds.groups is not None
    fit_kw = {"sequence_ids": ds.groups[train]} if seq and _takes(est.fit, "sequence_ids") else {}

    def predict(idx: np.ndarray) -> np.ndarray:
        kw = {"sequence_ids": ds.groups[idx]} if seq and _takes(est.predict, "sequence_ids") else {}
        return np.asarray(est.predict(take(idx), **kw), dtype=float).reshape(len(idx), -1)

    t0 = time.perf_counter()
    est.fit(take(train), Y[train], **fit_kw)
    fit_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    pred = predict(test)
    predict_s = time.perf_counter() - t0
    pred_tr = predict(train)
    config = getattr(est, "config_", None)
    row: dict[str, Any] = {
        "spec": spec,
        "seed": seed,
        "n_train": len(train),
        "n_test": len(test),
        "input": MODELS.get(parse_spec(spec)[0]).tags.get("input", "series"),
        "sequences": bool(fit_kw),
        "network_config": getattr(config, "name", None),
    }
    _axis_scores(row, Y[test], pred, axes, "")
    phys = physical_targets(ds)
    if phys is not None:
        true_mm, to_mm, unit = phys
        _axis_scores(row, true_mm[test], to_mm(pred), axes, f"_{unit}")
    row["train_mean_mae"] = float(np.abs(pred_tr - Y[train]).mean())
    row["fit_seconds"] = fit_s
    row["predict_seconds"] = predict_s
    row["response_ms"] = response_time_ms(est, take(test[:1]))
    row["n_parameters"] = n_parameters(est)
    return row, est, pred


def regression_score_keys(axes: list[str], unit: str | None) -> list[str]:
    """The numeric columns of a regression row that get a mean and CI over seeds."""
    suffixes = ["", f"_{unit}"] if unit else [""]
    keys = [f"{s}_{a}{u}" for u in suffixes for a in axes for s in _AXIS_SCORES]
    keys += [f"{k}{u}" for u in suffixes[1:] for k in ("mean_mae", "mean_euclidean_error")]
    return keys + list(_REGRESSION_EXTRA)


def summarise_regression(
    rows: list[dict[str, Any]], specs: list[str], keys: list[str]
) -> list[dict[str, Any]]:
    """Per-model means and 95% CIs (clipped at 0: errors and times) over seeds."""
    from assemblykit.evaluate import mean_ci

    out = []
    for spec in specs:
        mine = [r for r in rows if r["spec"] == spec]
        if not mine:
            continue
        entry: dict[str, Any] = {
            "spec": spec,
            "n_seeds": len(mine),
            "input": mine[0]["input"],
            "sequences": mine[0]["sequences"],
            "network_config": mine[0]["network_config"],
        }
        for key in keys:
            vals = [r[key] for r in mine if r.get(key) is not None]
            m, ci = mean_ci(vals, bounds=(0.0, math.inf)) if vals else (None, None)
            entry[key] = m
            entry[f"{key}_ci95"] = ci
            entry[f"{key}_per_seed"] = vals
        out.append(entry)
    return out


#: The spec-like name of the reference row of a regression bench.
REFERENCE = "training median (reference)"


def median_reference(
    ds, splits: list[tuple[np.ndarray, np.ndarray]], seeds: int, axes: list[str]
) -> list[dict[str, Any]]:
    """Per seed, the scores of predicting every test sample as the per-axis median of the
    training targets: the floor a model has to beat (a model that learned nothing from
    its input scores about this), on the same splits as the models."""
    Y = np.asarray(ds.targets, dtype=float).reshape(len(ds), -1)
    phys = physical_targets(ds)
    rows = []
    for seed in range(seeds):
        train, test = splits[seed]
        pred = np.repeat(np.median(Y[train], axis=0)[None], len(test), axis=0)
        row: dict[str, Any] = {"spec": REFERENCE, "seed": seed, "n_train": len(train),
                               "n_test": len(test), "input": None, "sequences": False,
                               "network_config": None}  # fmt: skip
        _axis_scores(row, Y[test], pred, axes, "")
        if phys is not None:
            true_mm, to_mm, unit = phys
            _axis_scores(row, true_mm[test], to_mm(pred), axes, f"_{unit}")
        rows.append(row)
    return rows


def run_regression_bench(
    cfg: BenchConfig,
    ds,
    *,
    progress: bool = True,
    run_dir: str | Path | None = None,
    workers: int = 1,
    reuse: list[str | Path] | None = None,
) -> dict[str, Any]:
    """The regression path of :func:`run_bench` (every spec a regressor)."""
    if ds.targets is None:
        raise DataError(
            f"dataset {cfg.dataset!r} has no regression targets (Dataset.targets); "
            "bench compares regressors on targets"
        )
    splits = regression_splits(ds, cfg)
    if cfg.sequences and ds.groups is None:
        raise DataError(f"dataset {cfg.dataset!r} has no groups; --sequences needs Dataset.groups")
    axes = target_axes(ds)
    phys = physical_targets(ds)
    unit = phys[2] if phys else None
    name = ds.meta.get("name") or Path(cfg.dataset).stem
    jobs = [(spec, seed) for spec in cfg.models for seed in range(cfg.seeds)]
    run, journal = open_run(cfg, name, run_dir, total=len(jobs))
    cfg.to_toml(run / "config.toml")
    reuse_fits(cfg, journal, reuse, jobs, splits, regression_splits, ds)

    rows: list[dict[str, Any]] = []
    histories: dict[str, list[dict[str, Any]]] = {}
    scatter: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    with journal.interruptible(late="complete"):  # to the last output written
        if workers > 1:
            _parallel_fits(cfg, "regression", jobs, splits, journal, workers, progress)
        with _progress(progress) as bar:
            task = bar.add_task("bench", total=len(jobs), completed=len(journal)) if bar else None
            for spec, seed in jobs:
                uid = f"{spec} seed {seed}"
                fitted = uid not in journal
                if fitted:
                    if bar:
                        bar.update(task, description=f"{spec} seed {seed}")
                    train, test = splits[seed]
                    row, est, pred = fit_and_score_regression(
                        spec, ds, train, test, seed=seed, cfg=cfg
                    )
                    history = _history(est) if seed == 0 else None
                else:  # finished before an interruption: kept, not refitted
                    rec = journal.get(uid)
                    row, pred, history = rec["row"], rec["pred"], rec.get("history")
                    test = splits[seed][1]
                rows.append(row)
                if seed == 0:
                    true = ds.targets.reshape(len(ds), -1)[test]
                    scatter[spec] = (phys[0][test], phys[1](pred)) if phys else (true, pred)
                    if history:
                        histories[spec] = history
                if fitted:
                    write_csv(run / "results.csv", rows)
                    if bar:
                        bar.advance(task)
                    rec = {"row": row, "pred": pred if seed == 0 else None, "history": history}
                    journal.record(uid, rec)  # may stop here
            write_csv(run / "results.csv", rows)

        keys = regression_score_keys(axes, unit)
        info = ds.describe()
        if ds.images is not None:
            info["images"] = list(ds.images.shape[1:])
        doc = json_safe(
            {
                "task": "regression",
                "dataset": cfg.dataset,
                "dataset_info": info,
                "split": cfg.split,
                "seeds": cfg.seeds,
                "test_size": cfg.test_size if cfg.split != "archive" else None,
                "quick": cfg.quick,
                "sequences": cfg.sequences,
                "axes": axes,
                "target_units": list(ds.target_units or ()),
                "physical_unit": unit,
                "target_scale": ds.meta.get("target_scale") if unit else None,
                "models": summarise_regression(rows, cfg.models, keys),
                "reference": summarise_regression(
                    median_reference(ds, splits, cfg.seeds, axes), [REFERENCE], keys
                )[0],
                "reference_note": (
                    "every test sample predicted as the per-axis median of the training "
                    "targets, on the same splits; a model's MAE / this MAE below 1 is what "
                    "it learned from its input"
                ),
                "paired_tests": pairwise_tests(rows, cfg.models, key="mean_mae"),
                "paired_test_note": (
                    "per-seed test MAE averaged over the target axes; Wilcoxon signed-rank for "
                    "n >= 6 seeds, paired t-test below"
                ),
                "response_time_note": (
                    f"median of {RESPONSE_REPEATS} predict calls on one test sample after "
                    f"{RESPONSE_WARMUP} warm-up calls, device {cfg.device!r}, preprocessing included"
                ),
                "reused_fits": reused_from(journal),
                "run_dir": str(run),
            }
        )
        write_json(run / "metrics.json", doc)
        if cfg.figures:
            write_regression_report(run, doc, scatter, histories, cfg)
        journal.finish()
    return doc


def _with_ci(m: dict[str, Any], key: str, digits: int = 3) -> str:
    v, ci = m.get(key), m.get(f"{key}_ci95")
    if v is None:
        return "–"
    return f"{v:.{digits}f}" + (f" [{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]" if ci else "")


def plot_pred_vs_true(
    true: np.ndarray, pred: np.ndarray, axes: list[str], units: list[str], path: Path, title: str
) -> Path:
    """Predicted against true value, one panel per target axis (``units`` one per axis),
    with the identity line."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from assemblykit._io import atomic_path

    d = len(axes)
    fig, panels = plt.subplots(1, d, figsize=(3.6 * d, 3.5), squeeze=False)
    for k, (ax, a, unit) in enumerate(zip(panels[0], axes, units, strict=True)):
        t, p = true[:, k], pred[:, k]
        lo, hi = float(min(t.min(), p.min())), float(max(t.max(), p.max()))
        ax.plot([lo, hi], [lo, hi], "k--", lw=0.8)
        ax.plot(t, p, ".", ms=4, alpha=0.7)
        ax.set_xlabel(f"true {a} [{unit}]")
        ax.set_ylabel(f"predicted {a} [{unit}]")
        ax.set_title(f"{a}: MAE {np.abs(p - t).mean():.3g} {unit}", fontsize=9)
        ax.set_aspect("equal", adjustable="datalim")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
    plt.close(fig)
    return path


def write_regression_report(
    run: Path, doc: dict[str, Any], scatter, histories, cfg: BenchConfig
) -> None:
    """report.md/html of a regression bench: the Table-1 and Table-2 analogues of seed 003,
    a bar chart of MAE with CIs, predicted-vs-true scatters (seed 0), learning curves."""
    from assemblykit.evaluate import Report
    from assemblykit.evaluate._plots import plot_accuracy_ci, plot_learning_curves

    models, axes, unit = doc["models"], doc["axes"], doc["physical_unit"]
    units = doc["target_units"] if len(doc["target_units"]) == len(axes) else ["?"] * len(axes)
    sfx = f"_{unit}" if unit else ""
    shown = [unit] * len(axes) if unit else units
    configs = sorted({m["network_config"] for m in models if m["network_config"]})
    produced = (
        f"{cfg.split} split, {cfg.seeds} seed(s), device {cfg.device}"
        + (", quick" if cfg.quick else "")
        + (f", network config {'/'.join(configs)}" if configs else "")
    )
    rep = Report(f"bench (regression): {cfg.dataset} ({produced})")
    info = doc["dataset_info"]
    img = f", images {tuple(info['images'])}" if "images" in info else ""
    rep.text(
        f"Dataset {cfg.dataset}: {info['n']} samples{img}; targets {', '.join(axes)}"
        + (f", scaled; errors in {unit} via meta['target_scale']" if unit else "")
        + f". Produced by: {produced}."
    )
    _reused_text(rep, doc)
    from assemblykit.registry import MODELS, parse_spec

    seeds = {MODELS.get(parse_spec(m["spec"])[0]).tags.get("seed") for m in models}
    # seed 002 (6-DoF visuo-tactile) reports the mean error per axis in its Tables 1 and 2
    paper = "seed 002 Tables 1-2" if seeds == {"002"} else "seed 003 Table 1"
    rep.heading(f"Error per axis ({paper} analogue)")
    heads = ["model"]
    for a, u in zip(axes, shown, strict=True):
        heads += [f"{a} max AE [{u}]", f"{a} min AE [{u}]", f"{a} mean AE [{u}]"]
    rep.table(
        heads,
        [
            [m["spec"]]
            + [
                _with_ci(m, f"{s}_{a}{sfx}")
                for a in axes
                for s in ("max_abs_error", "min_abs_error", "mae")
            ]
            for m in [*models, doc["reference"]]
        ],
        caption=(
            "test set; AE = absolute error; max / min / mean over the test samples (seed 003 "
            "Eq. 12-14), each the mean over seeds [95% Student-t CI]; the last row is "
            "the reference: " + doc["reference_note"]
        ),
    )
    ref = doc["reference"]
    rep.heading("Mean AE relative to the training median")
    rep.table(
        ["model"] + [f"{a} MAE / reference" for a in axes],
        [
            [m["spec"]]
            + [
                None if not ref[f"mae_{a}{sfx}"] else m[f"mae_{a}{sfx}"] / ref[f"mae_{a}{sfx}"]
                for a in axes
            ]
            for m in models
        ],
        caption="means over seeds; 1 = no better than predicting the training median",
    )
    if unit:
        rep.heading("Error per axis in the targets' scale")
        rep.table(
            ["model"] + [f"{a} {s}" for a in axes for s in ("max AE", "min AE", "mean AE", "RMSE")],
            [
                [m["spec"]]
                + [
                    _with_ci(m, f"{s}_{a}", 4)
                    for a in axes
                    for s in ("max_abs_error", "min_abs_error", "mae", "rmse")
                ]
                for m in models
            ],
            caption=f"targets as stored ({doc['target_scale'].get('formula', 'scaled')})",
        )
    rep.heading("Size and speed (seed 003 Table 2 analogue: parameters, response time)")
    rep.table(
        ["model", "network config", "params", "params (M)", "response (ms)"]
        + [f"{a} mean AE [{u}]" for a, u in zip(axes, shown, strict=True)]
        + ["train mean AE", "fit s", "predict s (test set)"],
        [
            [
                m["spec"],
                m["network_config"] or "–",
                None if m["n_parameters"] is None else int(m["n_parameters"]),
                None if m["n_parameters"] is None else m["n_parameters"] / 1e6,
                m["response_ms"],
                *[m[f"mae_{a}{sfx}"] for a in axes],
                m["train_mean_mae"],
                m["fit_seconds"],
                m["predict_seconds"],
            ]
            for m in models
        ],
        caption=doc["response_time_note"] + "; means over seeds",
    )
    key = f"mean_mae{sfx}"
    rep.figure(
        plot_accuracy_ci(
            models, run / "mae_ci.png", metric=key, title=f"{cfg.dataset} ({produced})", xlim=None
        ),
        f"test MAE averaged over axes [{'/'.join(dict.fromkeys(shown))}] per model, 95% CI",
    )
    rep.heading("Paired tests between models")
    rep.text(doc["paired_test_note"])
    rep.table(
        ["model A", "model B", "test", "mean diff", "p-value"],
        [
            [t["a"], t["b"], t["test"], t["mean_difference"], t["p_value"]]
            for t in doc["paired_tests"]
        ],
    )
    rep.heading("Predicted against true (seed 0 test set)")
    for i, m in enumerate(models):
        if m["spec"] not in scatter:
            continue
        true, pred = scatter[m["spec"]]
        p = plot_pred_vs_true(
            true,
            pred,
            axes,
            shown,
            run / f"pred_vs_true_{i:02d}.png",
            f"{m['spec']} ({produced})",
        )
        rep.figure(p, f"predicted vs true: {m['spec']}")
    lc = plot_learning_curves(histories, run / "learning_curves.png")
    if lc is not None:
        rep.heading("Learning curves (seed 0)")
        rep.figure(lc, "training and validation loss per epoch")
    rep.write(run)

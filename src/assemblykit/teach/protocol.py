"""Seed 004's pattern-recognition protocol beside a group-aware one (``assemblykit teach bench``).

Two ways to turn 45 demonstrations into train and test sets, run on the same models and
seeds:

``seed``   (seed 004 §2.4.1) augment every demonstration x5 (45 -> 270 samples), then split
           the 270 samples 67 / 20 / 13 stratified by class. Copies of one demonstration
           land on both sides, so the test set contains near-duplicates of training data.
``group``  split the *demonstrations* 67 / 20 / 13 first (stratified), augment the training
           demonstrations only, test on untouched held-out demonstrations. This is what a new
           operator's demonstration would meet.

In both the model trains on the train + validation parts (the networks of the zoo hold out
their own stratified ``valid_fraction`` of that for checkpoint selection, the seed's best
validation-accuracy epoch), and the pose channels are z-scored with statistics of the
training part only (:class:`~assemblykit.teach.preprocess.TrajectoryScaler`). Fitting and
scoring is the bench's :func:`~assemblykit.tasks.bench.fit_and_score`; per-model means, 95% CIs
and paired tests are :func:`~assemblykit.tasks.bench.summarise` and
:func:`~assemblykit.tasks.bench.pairwise_tests` run per protocol. What the report adds is how
much accuracy *survives* the group-aware split: per model, group-aware accuracy over seed-
protocol accuracy, and a paired test of the two over seeds.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from assemblykit._io import json_safe, write_csv, write_json
from assemblykit.config import Config
from assemblykit.data import Dataset, train_val_test_split
from assemblykit.errors import ConfigError, DataError
from assemblykit.registry import parse_spec
from assemblykit.teach.augment import MODES, augment
from assemblykit.teach.preprocess import SERIES_LENGTH, TrajectoryScaler

PROTOCOLS = ("seed", "group")
#: seed 004 Table 5 plus two time-series baselines.
DEFAULT_MODELS = (
    "bilstm-attention",
    "random-forest",
    "cnn1d",
    "gru",
    "tcn",
    "knn-dtw",
    "minirocket",
)
#: Presets: the seed's 45 demonstrations and a larger collection.
PRESETS: dict[str, dict[str, Any]] = {
    "seed": {"n_per_class": 15, "seeds": 5},
    "large": {"n_per_class": 50, "seeds": 5},
}


@dataclasses.dataclass
class TeachBenchConfig(Config):
    """What ``teach bench`` compares, on which demonstrations, under which protocols."""

    config_type: ClassVar[str] = "teach-bench"

    data: str
    models: list[str] = dataclasses.field(default_factory=lambda: list(DEFAULT_MODELS))
    protocols: list[str] = dataclasses.field(default_factory=lambda: list(PROTOCOLS))
    seeds: int = 5
    fractions: list[float] = dataclasses.field(default_factory=lambda: [0.67, 0.20, 0.13])
    augment_factor: int = 5
    augment_mode: str = "each"
    length: int = SERIES_LENGTH
    n_per_class: int = 0
    record_seed: int = 0
    quick: bool = False
    device: str = "auto"
    out: str = "runs"
    figures: bool = True

    def __post_init__(self) -> None:
        if not self.models:
            raise ConfigError("teach bench needs at least one --model")
        for spec in self.models:
            parse_spec(spec)
        bad = [p for p in self.protocols if p not in PROTOCOLS]
        if bad or not self.protocols:
            raise ConfigError(
                f"protocols must be a non-empty subset of {PROTOCOLS}, got {self.protocols}"
            )
        if not (isinstance(self.seeds, int) and self.seeds >= 1):
            raise ConfigError(f"seeds must be a positive integer, got {self.seeds!r}")
        if len(self.fractions) != 3 or min(self.fractions) < 0 or self.fractions[2] <= 0:
            raise ConfigError(
                f"fractions must be 3 shares (train, val, test > 0), got {self.fractions}"
            )
        if not (isinstance(self.augment_factor, int) and self.augment_factor >= 0):
            raise ConfigError(
                f"augment_factor must be a non-negative integer, got {self.augment_factor!r}"
            )
        if self.augment_mode not in MODES:
            raise ConfigError(f"augment_mode must be one of {MODES}, got {self.augment_mode!r}")
        if self.n_per_class < 0 or self.length < 2:
            raise ConfigError("n_per_class must be >= 0 and length >= 2")


@dataclasses.dataclass
class ProtocolSplit:
    """One protocol's data for one seed: indices into ``data``."""

    data: Dataset
    train: np.ndarray
    test: np.ndarray
    leaked_test_fraction: float  # test samples whose demonstration is also in train


def protocol_split(ds: Dataset, protocol: str, seed: int, cfg: TeachBenchConfig) -> ProtocolSplit:
    """Build the train/test data of ``protocol`` for ``seed`` from the original
    demonstrations ``ds`` (one sample per demonstration, ``groups`` = demonstration ids)."""
    if ds.y is None or ds.groups is None:
        raise DataError("teach bench needs labelled demonstrations with groups (demonstration ids)")
    if protocol == "seed":
        aug = augment(
            ds, cfg.augment_factor, np.random.default_rng([seed, 1]), mode=cfg.augment_mode
        )
        tr, va, te = train_val_test_split(aug.y, cfg.fractions, random_state=seed)
        data, train, test = aug, np.sort(np.concatenate([tr, va])), te
    elif protocol == "group":
        tr, va, te = train_val_test_split(ds.y, cfg.fractions, groups=ds.groups, random_state=seed)
        train_demos = ds.subset(np.sort(np.concatenate([tr, va])))
        aug = augment(
            train_demos, cfg.augment_factor, np.random.default_rng([seed, 1]), mode=cfg.augment_mode
        )
        test_ds = ds.subset(te)
        data = Dataset.concat([aug, test_ds])
        train, test = np.arange(len(aug)), np.arange(len(aug), len(data))
    else:
        raise ConfigError(f"protocol must be one of {PROTOCOLS}, got {protocol!r}")
    leaked = float(np.isin(data.groups[test], data.groups[train]).mean()) if len(test) else 0.0
    scaler = TrajectoryScaler().fit(data.X[train])
    data = dataclasses.replace(data, X=scaler.transform(data.X))
    return ProtocolSplit(data, train, test, leaked)


def load_demonstrations(cfg: TeachBenchConfig) -> Dataset:
    """The demonstrations ``cfg.data`` holds (recorded first when ``cfg.n_per_class > 0``
    and the folder has none)."""
    from assemblykit.teach.demonstrations import (
        TeachConfig,
        demonstration_files,
        read_demonstrations,
        record_demonstrations,
    )

    path = Path(cfg.data)
    if cfg.n_per_class > 0:
        have = list(path.glob("*.csv")) if path.is_dir() else []
        if not have:
            record_demonstrations(
                TeachConfig(n_per_class=cfg.n_per_class, seed=cfg.record_seed), path
            )
    demonstration_files(path)
    return read_demonstrations(path, length=cfg.length)


def run_teach_bench(
    cfg: TeachBenchConfig, *, progress: bool = True, run_dir: str | Path | None = None
) -> dict[str, Any]:
    """Run every model under every protocol and seed; write a run directory.

    Returns the document saved as ``metrics.json`` (``run_dir`` names the folder).
    """
    from assemblykit.evaluate import make_run_dir
    from assemblykit.tasks.bench import (
        BenchConfig,
        _progress,
        fit_and_score,
        pairwise_tests,
        summarise,
    )

    ds = load_demonstrations(cfg)
    run = Path(run_dir) if run_dir else make_run_dir(cfg.out, "teach")
    run.mkdir(parents=True, exist_ok=True)
    cfg.to_toml(run / "config.toml")
    bench_cfg = BenchConfig(
        dataset=cfg.data, models=list(cfg.models), split="group", seeds=cfg.seeds,
        quick=cfg.quick, device=cfg.device, out=cfg.out, figures=False,
    )  # fmt: skip
    rows: list[dict[str, Any]] = []
    histories: dict[str, list[dict[str, Any]]] = {}
    jobs = [(p, seed) for p in cfg.protocols for seed in range(cfg.seeds)]
    with _progress(progress) as bar:
        task = bar.add_task("teach bench", total=len(jobs) * len(cfg.models)) if bar else None
        for protocol, seed in jobs:
            split = protocol_split(ds, protocol, seed, cfg)
            for spec in cfg.models:
                if bar:
                    bar.update(task, description=f"{protocol} seed {seed}: {spec}")
                row, est = fit_and_score(
                    spec, split.data, split.train, split.test, seed=seed, cfg=bench_cfg
                )
                row = {
                    "protocol": protocol,
                    **row,
                    "leaked_test_fraction": split.leaked_test_fraction,
                    "n_train_demos": int(len(np.unique(split.data.groups[split.train]))),
                    "n_test_demos": int(len(np.unique(split.data.groups[split.test]))),
                }
                rows.append(row)
                if seed == 0 and getattr(est, "history_", None):
                    histories[f"{protocol}: {spec}"] = est.history_
                write_csv(run / "results.csv", rows)
                if bar:
                    bar.advance(task)
    per_protocol = {}
    for protocol in cfg.protocols:
        mine = [r for r in rows if r["protocol"] == protocol]
        per_protocol[protocol] = {
            "models": summarise(mine, list(cfg.models), ds.n_classes),
            "paired_tests": pairwise_tests(mine, list(cfg.models)),
            "leaked_test_fraction": float(np.mean([r["leaked_test_fraction"] for r in mine])),
            "n_train": int(np.mean([r["n_train"] for r in mine])),
            "n_test": int(np.mean([r["n_test"] for r in mine])),
        }
    doc = json_safe(
        {
            "data": cfg.data,
            "dataset_info": {**ds.describe(), "class_names": list(ds.class_names)},
            "seeds": cfg.seeds,
            "quick": cfg.quick,
            "fractions": list(cfg.fractions),
            "augment_factor": cfg.augment_factor,
            "protocols": per_protocol,
            "survival": survival(rows, list(cfg.models)) if len(cfg.protocols) == 2 else [],
            "run_dir": str(run),
        }
    )
    write_json(run / "metrics.json", doc)
    if cfg.figures:
        write_teach_report(run, doc, ds, histories, cfg)
    return doc


def survival(rows: list[dict[str, Any]], specs: list[str]) -> list[dict[str, Any]]:
    """Per model: seed-protocol and group-aware test accuracy (mean, 95% CI), the drop,
    the share retained and a paired test over seeds."""
    from assemblykit.evaluate import mean_ci, paired_test

    out = []
    for spec in specs:
        acc = {
            p: {
                r["seed"]: r["test_accuracy"]
                for r in rows
                if r["spec"] == spec and r["protocol"] == p
            }
            for p in PROTOCOLS
        }
        seeds = sorted(set(acc["seed"]) & set(acc["group"]))
        a = [acc["seed"][s] for s in seeds]
        b = [acc["group"][s] for s in seeds]
        ma, cia = mean_ci(a, bounds=(0.0, 1.0))
        mb, cib = mean_ci(b, bounds=(0.0, 1.0))
        out.append(
            {
                "spec": spec,
                "seed_protocol_accuracy": ma,
                "seed_protocol_ci95": cia,
                "group_aware_accuracy": mb,
                "group_aware_ci95": cib,
                "drop": ma - mb,
                "retained": mb / ma if ma else None,
                "paired_test": paired_test(a, b),
            }
        )
    return out


def write_teach_report(
    run: Path, doc: dict[str, Any], ds: Dataset, histories, cfg: TeachBenchConfig
) -> None:
    from assemblykit.evaluate import Report
    from assemblykit.evaluate._plots import plot_accuracy_ci, plot_confusion, plot_learning_curves

    info = doc["dataset_info"]
    rep = Report(f"teach bench: {cfg.data} ({cfg.seeds} seeds{', quick' if cfg.quick else ''})")
    counts = ", ".join(
        f"{c}: {k}" for c, k in zip(info["class_names"], info["class_counts"], strict=True)
    )
    rep.text(
        f"{info['n']} demonstrations ({counts}), pose series of {info['channels']} channels x "
        f"{info['length']} steps; augmentation x{cfg.augment_factor} ({cfg.augment_mode}); split "
        f"{'/'.join(str(round(100 * f / sum(cfg.fractions))) for f in cfg.fractions)} "
        "(train/val/test; models train on train+val)."
    )
    rep.text(
        "Protocols: 'seed' augments every demonstration and then splits the samples (seed 004 "
        "§2.4.1: copies of a demonstration can be on both sides); 'group' splits the "
        "demonstrations first and augments the training side only (tests on unseen "
        "demonstrations)."
    )
    if doc["survival"]:
        rep.heading("How much accuracy survives the group-aware split")
        rep.table(
            [
                "model",
                "seed protocol acc",
                "95% CI",
                "group-aware acc",
                "95% CI",
                "drop",
                "retained",
                "paired test",
                "p-value",
            ],  # fmt: skip
            [
                [
                    s["spec"],
                    s["seed_protocol_accuracy"],
                    s["seed_protocol_ci95"],
                    s["group_aware_accuracy"],
                    s["group_aware_ci95"],
                    s["drop"],
                    s["retained"],
                    s["paired_test"]["test"],
                    s["paired_test"]["p_value"],
                ]  # fmt: skip
                for s in doc["survival"]
            ],
            caption="test accuracy, means over seeds (Student t 95% CI); paired over seeds",
        )
        rep.text(
            "Share of the seed protocol's test samples whose demonstration is also in training: "
            f"{doc['protocols']['seed']['leaked_test_fraction']:.3f} (group-aware: "
            f"{doc['protocols']['group']['leaked_test_fraction']:.3f})."
        )
    for protocol, res in doc["protocols"].items():
        models = res["models"]
        rep.heading(f"Protocol '{protocol}': model comparison (seed 004 Table 5)")
        rep.text(f"about {res['n_train']} training and {res['n_test']} test samples per seed.")
        rep.table(
            ["model", "train acc", "test acc", "test acc 95% CI", "macro F1", "fit s"],
            [
                [
                    m["spec"],
                    m["train_accuracy"],
                    m["test_accuracy"],
                    m["test_accuracy_ci95"],
                    m["macro_f1"],
                    m["fit_seconds"],
                ]  # fmt: skip
                for m in models
            ],
        )
        rep.figure(
            plot_accuracy_ci(
                models, run / f"accuracy_{protocol}.png", title=f"protocol {protocol}"
            ),
            f"test accuracy with 95% CI, protocol {protocol}",
        )
        rep.heading(
            f"Protocol '{protocol}': per-class precision / recall / F1 (seed 004 Table 4)", 3
        )
        rep.table(
            ["model", "class", "precision", "recall", "F1"],
            [
                [m["spec"], c, m["precision"][i], m["recall"][i], m["f1"][i]]
                for m in models
                for i, c in enumerate(ds.class_names)
            ],
            caption="means over seeds",
        )
        rep.heading(f"Protocol '{protocol}': confusion matrices (seed 004 Table 3)", 3)
        for i, m in enumerate(models):
            rep.figure(
                plot_confusion(
                    np.array(m["confusion_matrix"]),
                    ds.class_names,
                    run / f"confusion_{protocol}_{i:02d}.png",
                    title=f"{protocol}: {m['spec']}",
                ),  # fmt: skip
                f"confusion matrix summed over seeds, {protocol}: {m['spec']}",
            )
        if res["paired_tests"]:
            rep.heading(f"Protocol '{protocol}': paired tests between models", 3)
            rep.table(
                ["model A", "model B", "test", "mean diff", "p-value"],
                [
                    [t["a"], t["b"], t["test"], t["mean_difference"], t["p_value"]]
                    for t in res["paired_tests"]
                ],
            )
    lc = plot_learning_curves(histories, run / "learning_curves.png")
    if lc is not None:
        rep.heading("Learning curves (seed 0)")
        rep.figure(lc, "training and validation loss / accuracy per epoch")
    rep.write(run)


__all__ = [
    "DEFAULT_MODELS",
    "PRESETS",
    "PROTOCOLS",
    "ProtocolSplit",
    "TeachBenchConfig",
    "load_demonstrations",
    "protocol_split",
    "run_teach_bench",
    "survival",
]

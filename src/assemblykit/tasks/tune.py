"""``assemblykit tune``: hyper-parameter search as in seed 001 §4.3, with Optuna.

Search space (seed 001 §4.3, KerasTuner random search there): 1–5 hidden layers of 32–512
units, activation ReLU / sigmoid / tanh, Adam with a learning rate in [1e-4, 1e-2]
(log-uniform); 10 trials x 30 epochs; 60/20/20 train/validation/test split by grid
position. For ``cnn1d`` (whose filter tuple a spec string cannot carry) the space is the
learning rate, kernel size 3–9, dense units 32–512 and dropout 0–0.5.

Samplers: ``random`` (Optuna's RandomSampler, the paper's random search) or ``tpe``
(Tree-structured Parzen Estimator). The objective is the validation MAE [mm] of a
regressor (minimised) or the validation accuracy of a classifier (maximised). With
``ray_address`` the trials run on a Ray cluster through Ray Tune with Optuna search (Ray is
imported only then; a clear error says how to install it).

The best configuration is refitted on train + validation and scored on the test part; the
run directory then holds ``trials.csv`` (one row per trial), ``best.json`` / ``best.toml``
(with the ``spec`` string that ``bench`` and :func:`assemblykit.tasks.peg.train_predictor`
accept), ``metrics.json``, ``report.md`` and the refitted best model as a predictor
(``predictor.json`` + ``model/``), so ``assemblykit assemble peg --model RUN_DIR`` runs it.

Interrupted work: each finished trial goes to the run's journal (``journal.jsonl``,
:class:`assemblykit._resume.Journal`). SIGINT/SIGTERM stops after the trial in progress
(exit code 130 / 143); the same command run again resumes the newest unfinished run of
the same configuration under ``out`` (or ``run_dir``): the finished trials are replayed
through the seeded sampler without refitting, so the remaining trials, the best
configuration and the test scores are those of an uninterrupted run. (Local Optuna runs;
``ray_address`` runs are not journalled.)
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from assemblykit._io import json_safe, write_csv, write_json
from assemblykit.config import Config
from assemblykit.errors import ConfigError

__all__ = ["SAMPLERS", "TuneConfig", "best_spec", "run_tune", "suggest"]

SAMPLERS = ("random", "tpe")
TUNABLE = ("dnn-regression", "dnn-classifier", "cnn1d")


@dataclasses.dataclass
class TuneConfig(Config):
    """What ``tune`` searches, on which data."""

    config_type: ClassVar[str] = "tune"

    dataset: str
    model: str = "dnn-regression"
    trials: int = 10
    epochs: int = 30
    sampler: str = "random"
    inputs: str = "all"
    window: int = 10
    per_episode: int = 10
    seed: int = 0
    device: str = "auto"
    out: str = "runs"

    def __post_init__(self) -> None:
        from assemblykit.registry import parse_spec

        name, _ = parse_spec(self.model)
        if name not in TUNABLE:
            raise ConfigError(f"tune: model must be one of {TUNABLE}, got {name!r}")
        if self.sampler not in SAMPLERS:
            raise ConfigError(f"tune: sampler must be one of {SAMPLERS}, got {self.sampler!r}")
        for key in ("trials", "epochs", "window", "per_episode"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"tune: {key} must be an int >= 1, got {v!r}")


def suggest(trial: Any, name: str) -> dict[str, Any]:
    """Parameters of one trial from an Optuna ``trial`` (seed 001 §4.3 space)."""
    lr = trial.suggest_float("lr", 1e-4, 1e-2, log=True)
    if name == "cnn1d":
        return {
            "lr": lr,
            "kernel_size": trial.suggest_int("kernel_size", 3, 9, step=2),
            "dense_units": trial.suggest_int("dense_units", 32, 512),
            "dropout": trial.suggest_float("dropout", 0.0, 0.5),
        }
    n_layers = trial.suggest_int("n_layers", 1, 5)
    units = [trial.suggest_int(f"units_{i}", 32, 512) for i in range(n_layers)]
    return {
        "hidden_units": "-".join(str(u) for u in units),
        "activation": trial.suggest_categorical("activation", ["relu", "sigmoid", "tanh"]),
        "lr": lr,
    }


def best_spec(name: str, params: dict[str, Any], epochs: int) -> str:
    """The spec string of a configuration (``name:key=value,...``)."""
    items = {**params, "max_epochs": epochs}
    return name + ":" + ",".join(f"{k}={v}" for k, v in items.items())


def _params_from_optuna(name: str, p: dict[str, Any]) -> dict[str, Any]:
    if name == "cnn1d":
        return {k: p[k] for k in ("lr", "kernel_size", "dense_units", "dropout")}
    units = [p[f"units_{i}"] for i in range(p["n_layers"])]
    return {"hidden_units": "-".join(map(str, units)), "activation": p["activation"], "lr": p["lr"]}


def _data(cfg: TuneConfig):
    from assemblykit.data import load
    from assemblykit.tasks.peg import peg_windows, split_positions

    ds = load(cfg.dataset)
    tr, va, te = split_positions(ds, random_state=cfg.seed)
    parts = [
        peg_windows(ds.subset(idx), inputs=cfg.inputs, window=cfg.window,
                    per_episode=cfg.per_episode, random_state=cfg.seed + k)
        for k, idx in enumerate((tr, va, te))
    ]  # fmt: skip
    return ds, parts


def _objective_value(
    name: str, kind: str, params: dict[str, Any], parts, cfg: TuneConfig, *, seed: int
):
    from assemblykit.tasks.bench import make_estimator
    from assemblykit.tasks.peg import _score

    w_tr, w_va = parts[0], parts[1]
    est = make_estimator(best_spec(name, params, cfg.epochs), seed=seed, device=cfg.device)
    # the tuner's validation part selects the trial; inside a fit the network keeps its
    # own 20 % hold-out for early stopping / best-epoch restore
    est.fit(w_tr.X, w_tr.targets if kind == "regressor" else w_tr.y)
    score = _score(est, kind, w_va.X, w_va)
    return (score["mae_mm"] if kind == "regressor" else score["accuracy"]), score


def run_tune(
    cfg: TuneConfig,
    *,
    ray_address: str | None = None,
    progress: bool = True,
    run_dir: str | Path | None = None,
) -> dict[str, Any]:
    """Run the search ``cfg`` describes; returns the document saved as ``metrics.json``."""
    import optuna

    from assemblykit.registry import MODELS, parse_spec
    from assemblykit.tasks.bench import open_run
    from assemblykit.tasks.peg import train_predictor

    name, _ = parse_spec(cfg.model)
    kind = "regressor" if MODELS.get(name).tags.get("kind") == "regressor" else "classifier"
    ds, parts = _data(cfg)
    run, journal = open_run(cfg, f"tune-{name}", run_dir, total=cfg.trials, what="trials")
    cfg.to_toml(run / "config.toml")
    # SIGINT/SIGTERM: stop after the trial in progress; one after the last trial lets the
    # refit and the outputs finish first
    with journal.interruptible(late="complete"):
        direction = "minimize" if kind == "regressor" else "maximize"
        sampler = (
            optuna.samplers.RandomSampler(seed=cfg.seed)
            if cfg.sampler == "random"
            else optuna.samplers.TPESampler(seed=cfg.seed)
        )
        rows: list[dict[str, Any]] = []
        t_all = time.perf_counter()
        if ray_address is not None:
            rows = _run_ray(cfg, name, kind, parts, direction, sampler, ray_address)
        else:
            optuna.logging.set_verbosity(optuna.logging.WARNING)
            study = optuna.create_study(direction=direction, sampler=sampler)

            def objective(trial):
                params = suggest(trial, name)
                spec = best_spec(name, params, cfg.epochs)
                uid = f"trial {trial.number}"
                if uid in journal:  # finished before an interruption: replayed, not refitted
                    row = journal.get(uid)
                    if row["spec"] != spec:
                        raise ConfigError(
                            f"{run}: trial {trial.number} was {row['spec']} but the sampler now "
                            f"draws {spec}; the run cannot be resumed, start a new one"
                        )
                    rows.append(row)
                    return row["value"]
                t0 = time.perf_counter()
                value, score = _objective_value(name, kind, params, parts, cfg, seed=cfg.seed)
                row = {"trial": trial.number, "value": value, "seconds": time.perf_counter() - t0,
                       "spec": spec, **params, **{f"val_{k}": v for k, v in score.items() if not isinstance(v, list)}}  # fmt: skip
                rows.append(row)
                write_csv(run / "trials.csv", rows)
                journal.record(uid, row)  # may stop here (SIGINT/SIGTERM)
                return value

            # Replaying the finished trials through the same seeded sampler draws exactly the
            # parameters an uninterrupted run draws next (TPE also sees the same values).
            study.optimize(objective, n_trials=cfg.trials, show_progress_bar=progress)
        write_csv(run / "trials.csv", rows)
        best = (min if direction == "minimize" else max)(rows, key=lambda r: r["value"])
        spec = best["spec"]
        # refit the best configuration on train + validation, score on test, keep it
        ntr = len(parts[0].X) // cfg.per_episode
        from assemblykit.tasks.peg import split_positions

        tr, va, te = split_positions(ds, random_state=cfg.seed)
        pred = train_predictor(
            ds, spec, run, inputs=cfg.inputs, window=cfg.window, per_episode=cfg.per_episode,
            train_idx=np.concatenate([tr, va]), seed=cfg.seed, device=cfg.device,
        )  # fmt: skip
        from assemblykit.tasks.peg import _score

        test = _score(pred.model, kind, parts[2].X, parts[2])
        best_doc = {
            "type": "tune-best",
            "spec": spec,
            "model": name,
            "objective": "validation MAE [mm]" if kind == "regressor" else "validation accuracy",
            "value": best["value"],
            "trial": best["trial"],
            "inputs": cfg.inputs,
            "window": cfg.window,
            "test": {k: v for k, v in test.items()},
        }
        write_json(run / "best.json", json_safe(best_doc))
        import tomli_w

        from assemblykit._io import write_text

        write_text(
            run / "best.toml",
            tomli_w.dumps(json_safe({k: v for k, v in best_doc.items() if k != "test"})),
        )
        doc = json_safe(
            {
                "dataset": cfg.dataset,
                "model": name,
                "sampler": cfg.sampler,
                "backend": "ray-tune+optuna" if ray_address else "optuna",
                "trials": rows,
                "best": best_doc,
                "n_train_episodes": ntr,
                "wall_seconds": time.perf_counter() - t_all,
                "run_dir": str(run),
            }
        )
        write_json(run / "metrics.json", doc)
        _report(run, doc, kind)
        journal.finish()
    return doc


def _report(run: Path, doc: dict[str, Any], kind: str) -> None:
    from assemblykit.evaluate import Report

    rep = Report(
        f"tune {doc['model']} on {doc['dataset']} ({doc['sampler']} sampler, {doc['backend']})"
    )
    rep.text(
        f"Best: {doc['best']['spec']} -> {doc['best']['objective']} {doc['best']['value']:.4g}; test {doc['best']['test']}"
    )
    keys = [k for k in doc["trials"][0] if k not in ("spec",)] if doc["trials"] else []
    rep.table(keys, [[r.get(k) for k in keys] for r in doc["trials"]], caption="one row per trial")
    rep.write(run)


def _run_ray(cfg, name, kind, parts, direction, sampler, address) -> list[dict[str, Any]]:
    try:
        import ray
        from ray import tune
        from ray.tune.search.optuna import OptunaSearch
    except ImportError:
        raise ConfigError(
            "--ray-address needs Ray Tune, which is not installed: pip install 'ray[tune]'"
        ) from None
    if not ray.is_initialized():
        ray.init(address=None if address == "local" else address, ignore_reinit_error=True)

    def space(trial):
        suggest(trial, name)

    def trainable(config):
        params = _params_from_optuna(name, config)
        value, _ = _objective_value(name, kind, params, parts, cfg, seed=cfg.seed)
        return {"value": value}

    search = OptunaSearch(
        space=space,
        metric="value",
        mode="min" if direction == "minimize" else "max",
        sampler=sampler,
    )
    tuner = tune.Tuner(
        trainable, tune_config=tune.TuneConfig(search_alg=search, num_samples=cfg.trials)
    )
    results = tuner.fit()
    rows = []
    for i, r in enumerate(results):
        params = _params_from_optuna(name, r.config)
        rows.append(
            {
                "trial": i,
                "value": r.metrics["value"],
                "spec": best_spec(name, params, cfg.epochs),
                **params,
            }
        )
    return rows


def tune_json(doc: dict[str, Any]) -> str:
    return json.dumps(doc, indent=2)

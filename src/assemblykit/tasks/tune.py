"""``assemblykit tune``: hyper-parameter search as in seed 001 §4.3, with Optuna.

Search space (seed 001 §4.3, KerasTuner random search there): 1–5 hidden layers of 32–512
units, activation ReLU / sigmoid / tanh, Adam with a learning rate in [1e-4, 1e-2]
(log-uniform); 10 trials x 30 epochs; 60/20/20 train/validation/test split by grid
position. For ``cnn1d`` (whose filter tuple a spec string cannot carry) the space is the
learning rate, kernel size 3–9, dense units 32–512 and dropout 0–0.5.

Samplers: ``random`` (Optuna's RandomSampler, the paper's random search) or ``tpe``
(Tree-structured Parzen Estimator). The objective is the validation MAE [mm] of a
regressor (minimised) or the validation accuracy of a classifier (maximised).

Workers: the trials run on a process pool (``workers``, default ``"auto"``: one process
per CPU) or, with ``ray_address``, as Ray tasks (Ray is imported only then; a clear error
says how to install it), through :func:`assemblykit.sim.record.run_episodes`. The results
are the same for any worker count and on Ray: the sampler draws the trials in waves whose
sizes do not depend on the workers (``random``: one wave of all trials, since its draws
do not depend on the values; ``tpe``: its ``TPE_STARTUP`` random start-up trials as one
wave, then one trial at a time, each seeing every value before it), the parameters are
drawn in the same order as a sequential ``study.optimize`` draws them, every fit is
seeded, and every trial runs with one torch thread (a float sum over another thread count
rounds differently).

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
configuration and the test scores are those of an uninterrupted run. With workers, the
trials already running when the signal came are finished and kept too.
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
from assemblykit.sim.record import run_episodes

__all__ = [
    "SAMPLERS",
    "TPE_STARTUP",
    "TuneConfig",
    "best_spec",
    "run_tune",
    "suggest",
    "trial_waves",
]

SAMPLERS = ("random", "tpe")
#: Random start-up trials of the ``tpe`` sampler (Optuna's default); they run as one wave.
TPE_STARTUP = 10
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
    workers: int | str | None = "auto",
    progress: bool = True,
    run_dir: str | Path | None = None,
) -> dict[str, Any]:
    """Run the search ``cfg`` describes; returns the document saved as ``metrics.json``.

    Parameters
    ----------
    cfg : TuneConfig
        The search.
    ray_address : str, optional
        Run the trials as Ray tasks on this cluster (``"auto"``, ``"HOST:PORT"``,
        ``"ray://HOST:10001"``, ``"local"``: :func:`assemblykit.sim.record.connect_ray`);
        needs ``pip install 'assemblykit[ray]'``.
    workers : int or "auto", default "auto"
        Trial processes (:func:`assemblykit.sim.record.resolve_workers`); 1 fits in this
        process. The results do not depend on it (nor on ``ray_address``), so it is not
        part of the run's configuration: a run may be resumed with another count.
    progress : bool, default True
        Show a progress bar.
    run_dir : path, optional
        Run directory (resumed when it holds an unfinished run of ``cfg``).
    """
    import optuna

    from assemblykit.registry import MODELS, parse_spec
    from assemblykit.sim.record import resolve_workers
    from assemblykit.tasks.bench import open_run
    from assemblykit.tasks.peg import train_predictor

    n_workers = resolve_workers(workers)  # a bad value fails before a run directory exists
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
            else optuna.samplers.TPESampler(seed=cfg.seed, n_startup_trials=TPE_STARTUP)
        )
        t_all = time.perf_counter()
        optuna.logging.set_verbosity(optuna.logging.WARNING)
        study = optuna.create_study(direction=direction, sampler=sampler)
        rows: list[dict[str, Any]] = []
        base = {"config": cfg.to_dict(), "name": name, "kind": kind, "parts": parts[:2]}
        for size in trial_waves(cfg.sampler, cfg.trials):
            # ask and draw one trial after the other: the order a sequential optimize uses
            asked = []
            for _ in range(size):
                trial = study.ask()
                asked.append((trial, suggest(trial, name)))
            uids = [f"trial {t.number}" for t, _ in asked]
            for (trial, params), uid in zip(asked, uids, strict=True):
                spec = best_spec(name, params, cfg.epochs)
                if uid in journal and journal.get(uid)["spec"] != spec:
                    raise ConfigError(
                        f"{run}: trial {trial.number} was {journal.get(uid)['spec']} but the "
                        f"sampler now draws {spec}; the run cannot be resumed, start a new one"
                    )
            # finished before an interruption: replayed from the journal, not refitted
            done = run_episodes(
                _tune_trial,
                [{**base, "trial": t.number, "params": p} for t, p in asked],
                keys=uids,
                workers=n_workers,
                ray_address=ray_address,
                progress=progress and size > 1,
                description=f"tune {name}",
                journal=journal,
            )
            for (trial, _), row in zip(asked, done, strict=True):
                rows.append(row)
                study.tell(trial, row["value"])
            write_csv(run / "trials.csv", rows)
        best = (min if direction == "minimize" else max)(rows, key=lambda r: r["value"])
        spec = best["spec"]
        # refit the best configuration on train + validation, score on test, keep it
        from assemblykit.tasks.peg import split_positions

        tr, va, te = split_positions(ds, random_state=cfg.seed)
        ntr = len(tr)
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
                "backend": f"optuna+ray {ray_address}" if ray_address else "optuna",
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


def trial_waves(sampler: str, trials: int) -> list[int]:
    """Sizes of the groups of trials drawn together (run in parallel), independent of
    the workers: ``random`` draws without looking at values, ``tpe`` only after its
    start-up trials.

    >>> trial_waves("random", 10), trial_waves("tpe", 12)
    ([10], [10, 1, 1])
    """
    if sampler == "random":
        return [trials]
    first = min(trials, TPE_STARTUP)
    return [first] + [1] * (trials - first)


def _tune_trial(p: dict[str, Any]) -> dict[str, Any]:
    """Fit and score one trial (top level: runs in worker processes and on Ray)."""
    import torch

    cfg = TuneConfig.from_dict(p["config"])
    name, kind, params = p["name"], p["kind"], p["params"]
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # the same float sums in this process, a worker or a Ray node
    try:
        t0 = time.perf_counter()
        value, score = _objective_value(name, kind, params, p["parts"], cfg, seed=cfg.seed)
        seconds = time.perf_counter() - t0
    finally:
        torch.set_num_threads(threads)
    return {"trial": p["trial"], "value": value, "seconds": seconds,
            "spec": best_spec(name, params, cfg.epochs), **params,
            **{f"val_{k}": v for k, v in score.items() if not isinstance(v, list)}}  # fmt: skip


def tune_json(doc: dict[str, Any]) -> str:
    return json.dumps(doc, indent=2)

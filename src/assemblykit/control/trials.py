"""Closed-loop trials on the twin: learned strategies against model-free baselines.

``assemblykit assemble peg`` runs :func:`run_peg_trials`: ``trials`` start states with
random errors uniform in ``±error_mm`` (default ±20 mm, the collection's error region),
each run by every strategy from the *same* start state and the same randomisation draw
(friction, stiffness, hole and grasp errors, sensor errors). Per strategy the report gives
the success rate with a 95 % **Wilson score** interval (a proportion near 0 or 1 keeps a
sensible interval, unlike the normal approximation), median seconds and control cycles to
insert (successful trials), peak contact force and the safety events by kind; figures
show success vs time, peak-force histograms, example force traces and XY paths, and a GIF
of one example trial rendered offscreen by MuJoCo (EGL when there is no display).

``assemblykit assemble btb`` runs :func:`run_btb_trials`: the seed-000 mating loop against
blind mating at the nominal position, both as registered strategies on the BtB twin through
the Robot protocol and the safety layer (the loop ``faults`` injects into).

Trials run in processes or on Ray through :func:`assemblykit.sim.record.run_episodes`;
every trial is seeded from ``(seed, trial index)``, so results do not depend on where they
ran.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from assemblykit._io import json_safe, write_csv, write_json
from assemblykit.config import Config
from assemblykit.control._btb_robot import BTB_REGION_RADIUS, btb_candidates  # noqa: F401
from assemblykit.control._loop import run_strategy
from assemblykit.control.safety import SAFETY_KINDS, SafetyLimits
from assemblykit.errors import ConfigError
from assemblykit.evaluate._stats import wilson_interval

__all__ = [
    "PegTrialConfig",
    "run_peg_trials",
    "SAFETY_VIOLATIONS_DEFINITION",
    "safety_counts",
    "summarise_trials",
    "wilson_interval",
]

LEARNED = "search-and-insert"
# Trial randomisation draws live far from the collection's episode indices (0, 1, ...), so
# a trial never replays a training episode's friction, errors and sensor noise.
_TRIAL_EPISODE_BASE = 1_000_000


@dataclasses.dataclass
class PegTrialConfig(Config):
    """Closed-loop peg trials (``assemblykit assemble peg``)."""

    config_type: ClassVar[str] = "peg-trials"

    model: str = ""
    trials: int = 200
    seed: int = 0
    error_mm: float = 20.0
    time_limit_s: float = 15.0
    strategies: list[str] = dataclasses.field(
        default_factory=lambda: ["search-and-hop", LEARNED, "spiral", "straight-descent"]
    )
    contact_force_n: float = 30.0
    search_force_n: float = 30.0
    max_force_n: float = 40.0
    max_step_mm: float = 2.0
    examples: int = 3
    gif: bool = True
    workers: int = 1
    out: str = "runs"
    predictor: str = "auto"

    def __post_init__(self) -> None:
        from assemblykit.control._onnx import BACKENDS

        if self.predictor not in BACKENDS:
            raise ConfigError(f"predictor must be one of {BACKENDS}, got {self.predictor!r}")
        if not isinstance(self.trials, int) or self.trials < 1:
            raise ConfigError(f"trials must be an int >= 1, got {self.trials!r}")
        if not self.error_mm > 0 or not self.time_limit_s > 0:
            raise ConfigError("error_mm and time_limit_s must be > 0")
        from assemblykit.registry import STRATEGIES

        for s in self.strategies:
            scene = STRATEGIES.get(s).tags.get("scene")
            if scene != "peg":
                peg = ", ".join(STRATEGIES.list(scene="peg"))
                raise ConfigError(
                    f"strategy {s!r} is for the {scene} scene, not the peg twin; peg strategies: {peg}"
                )
        learned = [s for s in self.strategies if STRATEGIES.get(s).tags.get("learned")]
        if learned and not self.model:
            raise ConfigError(f"strategies {learned} need a model (--model RUN_DIR)")


_PREDICTORS: dict[tuple[str, str], Any] = {}


def _predictor(path: str, backend: str = "auto") -> Any:
    """One loaded predictor per process (workers load it once, not per trial).

    ``backend``: ``auto`` runs the ONNX export when one made from these weights is present
    (``assemblykit export RUN_DIR --onnx``), the torch model otherwise; ``torch`` / ``onnx``
    force one (``onnx`` without a matching export is an error).
    """
    key = (str(path), backend)
    if key not in _PREDICTORS:
        import torch

        from assemblykit.control._onnx import load_predictor

        torch.set_num_threads(1)  # one trial per process: no thread oversubscription
        _PREDICTORS[key] = load_predictor(path, backend)
    return _PREDICTORS[key]


def _make_strategy(name: str, model: str, *, backend: str = "auto", **params: Any) -> Any:
    from assemblykit.registry import STRATEGIES

    if STRATEGIES.get(name).tags.get("learned"):
        return STRATEGIES.create(name, predictor=_predictor(model, backend), **params)
    return STRATEGIES.create(name, **params)


def _peg_trial(params: dict[str, Any]) -> list[dict[str, Any]]:
    """Every strategy on one start state (top level: picklable for processes and Ray)."""
    from assemblykit.control.twin_robot import PegTwinRobot
    from assemblykit.sim.peg import PegConfig

    scene = PegConfig.from_dict(params["scene"])
    limits = SafetyLimits(**params["limits"])
    out = []
    for name in params["strategies"]:
        strategy = _make_strategy(
            name, params["model"], backend=params.get("predictor", "auto"),
            contact_force_n=params["contact_force_n"], search_force_n=params["search_force_n"],
        )  # fmt: skip
        robot = PegTwinRobot(
            scene,
            episode=params["episode"],
            start_mm=tuple(params["start_mm"]),
            max_seconds=params["time_limit_s"] + 2.0,
        )
        t0 = time.perf_counter()
        res = run_strategy(
            robot,
            strategy,
            limits=limits,
            time_limit_s=params["time_limit_s"],
            record=params["record"],
        )
        row = res.to_dict()
        row.update(
            strategy=name,
            trial=params["trial"],
            start_mm=list(params["start_mm"]),
            start_error_mm=robot.start_error_mm.tolist(),
            final_error_mm=robot.true_error_mm().tolist(),
            wall_seconds=time.perf_counter() - t0,
        )
        out.append(row)
    return out


#: What ``safety_violations`` counts in every ``assemble`` summary (and in ``faults``).
SAFETY_VIOLATIONS_DEFINITION = (
    "trials in which the true contact force exceeded max_force_n at any sensor sample "
    "(retraction included); the safety layer's own stops are safety_stops (by kind in "
    "safety_by_kind): a refused step or workspace command never reaches the robot"
)


def safety_counts(
    rows: list[dict[str, Any]], max_force_n: float, kinds: tuple[str, ...] = SAFETY_KINDS
) -> dict[str, Any]:
    """``safety_violations`` (true over-force trials), ``safety_stops`` and
    ``safety_by_kind`` of trial rows with ``peak_force`` and ``safety_counts``."""
    counts = dict.fromkeys(kinds, 0)
    for r in rows:
        for k, v in r["safety_counts"].items():
            counts[k] = counts.get(k, 0) + v
    return {
        "safety_violations": int(sum(r["peak_force"] > max_force_n for r in rows)),
        "safety_stops": int(sum(counts.values())),
        "safety_by_kind": counts,
    }


def summarise_trials(
    rows: list[dict[str, Any]], strategies: list[str], *, max_force_n: float = 40.0
) -> dict[str, dict[str, Any]]:
    """Per strategy: success rate + Wilson 95 % CI, medians, peak force, safety violations
    and stops (:func:`safety_counts`)."""
    out: dict[str, dict[str, Any]] = {}
    for name in strategies:
        mine = [r for r in rows if r["strategy"] == name]
        n = len(mine)
        ok = [r for r in mine if r["success"]]
        peaks = [r["peak_force"] for r in mine]
        lat = [v for r in mine for v in r["latency_s"]]
        out[name] = {
            "trials": n,
            "successes": len(ok),
            "success_rate": len(ok) / n if n else None,
            "success_rate_ci95": wilson_interval(len(ok), n),
            "ci_method": "Wilson score",
            "median_seconds": float(np.median([r["seconds"] for r in ok])) if ok else None,
            "median_steps": float(np.median([r["steps"] for r in ok])) if ok else None,
            "peak_force_max": float(max(peaks)) if peaks else None,
            "peak_force_median": float(np.median(peaks)) if peaks else None,
            **safety_counts(mine, max_force_n),
            "status_counts": {
                s: sum(r["status"] == s for r in mine)
                for s in ("success", "blocked", "time_limit", "step_limit", "safety")
            },
            "cycle_latency_p50_ms": float(np.percentile(lat, 50) * 1e3) if lat else None,
            "cycle_latency_p99_ms": float(np.percentile(lat, 99) * 1e3) if lat else None,
        }
    return out


def _scene_config(model: str, scene: dict[str, Any] | None) -> dict[str, Any]:
    """The predictor's collection config (so the twin is the one it was trained on)."""
    from assemblykit.sim.peg import PegConfig

    base: dict[str, Any] = {}
    if model:
        info = _predictor(model).info
        base = dict(info.get("dataset_config") or {})
    base.update(scene or {})
    return PegConfig.from_dict(base).to_dict() if base else PegConfig().to_dict()


def run_peg_trials(
    cfg: PegTrialConfig,
    *,
    scene: dict[str, Any] | None = None,
    ray_address: str | None = None,
    progress: bool = True,
    run_dir: str | Path | None = None,
) -> dict[str, Any]:
    """Run the peg trials ``cfg`` describes; returns (and saves as metrics.json) the summary.

    Parameters
    ----------
    cfg : PegTrialConfig
    scene : dict, optional
        :class:`~assemblykit.sim.peg.PegConfig` fields overriding the predictor's collection
        config (e.g. ``hole_xyz_m`` to move the hole).
    ray_address : str, optional
        Run the trials on a Ray cluster.
    progress : bool
    run_dir : path, optional
        Default ``cfg.out/assemble-peg/<timestamp>``.
    """
    from assemblykit._resume import content_digest
    from assemblykit.sim.record import simulator_versions
    from assemblykit.tasks.bench import open_run

    scene_d = _scene_config(cfg.model, scene)
    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 1]))
    starts = rng.uniform(-cfg.error_mm, cfg.error_mm, size=(cfg.trials, 2))
    limits = SafetyLimits(max_force_n=cfg.max_force_n, max_step_mm=cfg.max_step_mm).to_dict()
    params = [
        {
            "scene": scene_d,
            "model": str(cfg.model),
            "strategies": list(cfg.strategies),
            "trial": i,
            "episode": _TRIAL_EPISODE_BASE + cfg.seed * 10_000 + i,
            "start_mm": starts[i].tolist(),
            "time_limit_s": cfg.time_limit_s,
            "limits": limits,
            "search_force_n": cfg.search_force_n,
            "contact_force_n": cfg.contact_force_n,
            "predictor": cfg.predictor,
            "record": i < cfg.examples,
        }
        for i in range(cfg.trials)
    ]
    run, journal = open_run(
        cfg, "assemble-peg", run_dir, total=cfg.trials, what="trials", drop=TRIAL_KEY_DROP,
        extra={"scene": scene_d, "simulator": simulator_versions(),
               "models": {str(m): content_digest(m) for m in [cfg.model]}},
    )  # fmt: skip
    with journal.interruptible(late="complete"):
        doc = _finish_peg_trials(cfg, params, run, journal, scene_d, limits, ray_address, progress)
        journal.finish()
    return doc


#: Config fields that do not change the trial results (kept out of the resume key).
TRIAL_KEY_DROP = ("out", "figures", "workers", "gif")


def _finish_peg_trials(cfg, params, run, journal, scene_d, limits, ray_address, progress):
    from assemblykit.sim.record import run_episodes

    run.mkdir(parents=True, exist_ok=True)
    cfg.to_toml(run / "config.toml")
    t0 = time.perf_counter()
    results = run_episodes(
        _peg_trial, params, keys=[f"trial{i:06d}" for i in range(len(params))],
        workers=cfg.workers, ray_address=ray_address, progress=progress,
        description="peg trials", journal=journal,
    )  # fmt: skip
    rows = [r for trial in results for r in trial]
    flat = [
        {k: v for k, v in r.items() if k not in ("trace", "latency_s", "safety_events")}
        for r in rows
    ]
    write_csv(run / "results.csv", flat)
    summary = summarise_trials(rows, list(cfg.strategies), max_force_n=cfg.max_force_n)
    doc = json_safe(
        {
            "task": "peg",
            "model": str(cfg.model),
            "trials": cfg.trials,
            "seed": cfg.seed,
            "start_error_mm": cfg.error_mm,
            "time_limit_s": cfg.time_limit_s,
            "safety_limits": limits,
            "ci_method": "Wilson score interval, 95 %",
            "strategies": summary,
            "wall_seconds": time.perf_counter() - t0,
            "run_dir": str(run),
            **_headline(summary, list(cfg.strategies)),
        }
    )
    write_json(run / "metrics.json", doc)
    events = [
        {"strategy": r["strategy"], "trial": r["trial"], **e}
        for r in rows
        for e in r["safety_events"]
    ]
    write_json(run / "safety_events.json", json_safe(events))
    from assemblykit.control._figures import write_trial_report

    write_trial_report(run, doc, rows, cfg, scene_d)
    return doc


def _headline(summary: dict[str, dict[str, Any]], strategies: list[str]) -> dict[str, Any]:
    """The top-level keys of ``--json``: each a dict strategy -> value."""
    keys = (
        "success_rate",
        "success_rate_ci95",
        "median_seconds",
        "peak_force_max",
        "safety_violations",
        "safety_stops",
    )
    out = {k: {s: summary[s].get(k) for s in strategies} for k in keys}
    return out | {"safety_violations_definition": SAFETY_VIOLATIONS_DEFINITION}


# ---- BtB connector mating (seed 000 §4.6.2) ---------------------------------------------------
#: Seconds per BtB trial (up to 9 pushes of ~0.18 s with retractions; one blind push).
BTB_TIME_LIMIT_S = {"btb-mating": 2.5, "btb-blind": 0.5}


def _btb_trial(params: dict[str, Any]) -> list[dict[str, Any]]:
    """Both BtB strategies on one start offset and one randomisation draw: the registered
    strategies (:mod:`assemblykit.control._btb_robot`) on :class:`BtbTwinRobot` through the
    safety layer, as every other closed loop and the ``faults`` runs; success needs the
    strategy's mate and the plug truly on the seat."""
    from assemblykit.control._btb_robot import BtbTwinRobot, btb_safety_limits
    from assemblykit.registry import STRATEGIES
    from assemblykit.sim.btb import BtbConfig

    cfg = BtbConfig.from_dict(params["scene"])
    limits = btb_safety_limits(params["max_force_n"])
    out = []
    for name in ("btb-mating", "btb-blind"):
        kw: dict[str, Any] = {"config": cfg}
        if name == "btb-mating":
            kw["predictor"] = _predictor(params["model"], params.get("predictor", "auto"))
        strategy = STRATEGIES.create(name, **kw)
        rng = np.random.default_rng(np.random.SeedSequence([params["seed"], params["trial"], 7]))
        tl = BTB_TIME_LIMIT_S[name]
        twin = BtbTwinRobot(cfg, rng, tuple(params["start_mm"]), max_seconds=tl + 1.0)
        t0 = time.perf_counter()
        res = run_strategy(twin, strategy, limits=limits, time_limit_s=tl)
        row = res.to_dict()
        row.update(
            strategy=name,
            trial=params["trial"],
            success=bool(res.success and twin.mated()),
            pushes=strategy.pushes,
            predicted=list(strategy.predicted),
            start_mm=list(params["start_mm"]),
            final_offset_mm=twin.true_offset_mm().tolist(),
            wall_seconds=time.perf_counter() - t0,
        )
        out.append(row)
    return out


def run_btb_trials(
    model: str,
    *,
    trials: int = 200,
    seed: int = 0,
    max_force_n: float = 40.0,
    scene: dict[str, Any] | None = None,
    workers: int = 1,
    ray_address: str | None = None,
    out: str = "runs",
    progress: bool = True,
    run_dir: str | Path | None = None,
    predictor: str = "auto",
) -> dict[str, Any]:
    """BtB trials: the mating loop vs blind mating at the nominal position, same starts.

    Start offsets are uniform in ±1.5 x the half-tolerance per axis (about 44 % of them
    inside the tolerance rectangle, where a blind push mates).
    """
    from assemblykit.control._figures import plot_peak_force
    from assemblykit.evaluate import Report, make_run_dir
    from assemblykit.sim.btb import BtbConfig
    from assemblykit.sim.record import run_episodes

    scene_d = BtbConfig.from_dict(scene or {}).to_dict()
    cfg = BtbConfig.from_dict(scene_d)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 2]))
    half = np.array([cfg.tolerance_x_mm, cfg.tolerance_y_mm]) / 2
    starts = rng.uniform(-1.5, 1.5, size=(trials, 2)) * half
    params = [
        {
            "scene": scene_d,
            "model": str(model),
            "trial": i,
            "seed": seed,
            "start_mm": starts[i].tolist(),
            "max_force_n": max_force_n,
            "predictor": predictor,
        }
        for i in range(trials)
    ]
    run = Path(run_dir) if run_dir else make_run_dir(out, "assemble-btb")
    t0 = time.perf_counter()
    results = run_episodes(
        _btb_trial,
        params,
        workers=workers,
        ray_address=ray_address,
        progress=progress,
        description="btb trials",
    )
    rows = [r for trial in results for r in trial]
    write_csv(
        run / "results.csv",
        [{k: v for k, v in r.items() if k not in ("safety_events", "trace", "latency_s")}
         for r in rows],
    )  # fmt: skip
    summary = {}
    for name in ("btb-mating", "btb-blind"):
        mine = [r for r in rows if r["strategy"] == name]
        ok = [r for r in mine if r["success"]]
        summary[name] = {
            "trials": len(mine), "successes": len(ok), "success_rate": len(ok) / len(mine),
            "success_rate_ci95": wilson_interval(len(ok), len(mine)), "ci_method": "Wilson score",
            "median_seconds": float(np.median([r["seconds"] for r in ok])) if ok else None,
            "median_pushes": float(np.median([r["pushes"] for r in ok])) if ok else None,
            "peak_force_max": float(max(r["peak_force"] for r in mine)),
            **safety_counts(mine, max_force_n),
            "status_counts": {k: sum(r["status"] == k for r in mine)
                              for k in sorted({r["status"] for r in mine})},
        }  # fmt: skip
    doc = json_safe({
        "task": "btb", "model": str(model), "trials": trials, "seed": seed, "max_force_n": max_force_n,
        "predictor": predictor, "safety_violations_definition": SAFETY_VIOLATIONS_DEFINITION,
        "ci_method": "Wilson score interval, 95 %", "strategies": summary,
        "wall_seconds": time.perf_counter() - t0, "run_dir": str(run),
        **_headline(summary, list(summary)),
    })  # fmt: skip
    write_json(run / "metrics.json", doc)
    rep = Report(f"assemble btb: {trials} trials, seed {seed}")
    rep.text("Mating loop (probe push -> region -> correcting offsets -> mate) vs blind mating at "
             "the start position, both through the safety layer (F/T stop 1.5 N under "
             f"{max_force_n:g} N); same start offsets (uniform in ±1.5 x half-tolerance) and "
             "randomisation draws. 'median sim s' is simulated time to the mate, retractions "
             "included; over-force trials count the true force above the limit.")  # fmt: skip
    rep.table(["strategy", "success rate", "95% CI (Wilson)", "median sim s", "median pushes", "peak |F| max [N]", "over-force trials", "safety stops"],
              [[k, v["success_rate"], v["success_rate_ci95"], v["median_seconds"], v["median_pushes"], v["peak_force_max"], v["safety_violations"], v["safety_stops"]] for k, v in summary.items()])  # fmt: skip
    rep.figure(
        plot_peak_force(rows, list(summary), run / "peak_force.png", max_force_n),
        "peak push force per trial",
    )
    rep.write(run)
    return doc


def train_btb_predictor(
    ds: Any, spec: str, out: str | Path, *, seed: int = 0, device: str = "auto"
) -> Any:
    """Fit a classifier spec on a BtB collection (1 x 50 Fz series) and save a predictor."""
    from assemblykit.control.predictor import Predictor
    from assemblykit.tasks.bench import make_estimator

    est = make_estimator(spec, seed=seed, device=device).fit(ds.X, ds.y)
    pred = Predictor(est, channels=ds.channel_names, window=ds.length, kind="classifier",
                     class_names=ds.class_names, info={"spec": spec, "task": "btb", "dataset_config": ds.meta.get("config")})  # fmt: skip
    pred.save(out)
    return pred

"""Closed-loop MPCC assembly on the twin (seed 003): robot, strategies, trials, aligner.

``assemblykit assemble mpcc --model RUN_DIR --trials N`` runs :func:`run_mpcc_trials`:
``trials`` start states, each a randomisation draw of the twin (lighting, colours, the
male's position, camera mounting) and a calibration error drawn from seed 003 §4.2's
distribution (:func:`draw_calibration_errors`: per-axis mean 1.31 / 1.15 mm, clipped to
±2.6 mm), run by every strategy from the same state:

- ``iterative-alignment`` with each ``--model`` (a DSNN variant saved by
  :func:`train_mpcc_aligner`): seed 003 Algorithm 1, then the spiral buckling search, then
  the fastening turn of the coupling ring (:class:`MpccAssembly`);
- ``calibration-only``: the calibrated placement straight to the buckling search (the RT18
  row of seed 003 Table 3).

Per strategy the summary gives ``success_at`` — the share of trials assembled (mated and
fastened, no safety stop) after at most 1, 5 and 10 buckling attempts, each with a 95 %
Wilson interval (seed 003 Fig. 9 / Table 3) — ``mean_abs_error_mm`` (x, y: the true offset
when the first press starts, i.e. after the alignment; the calibration error itself for
calibration-only), ``safety_violations`` and more. The run directory holds ``config.toml``,
``metrics.json``, ``results.csv``, ``report.md`` / ``report.html``, figures (success vs
buckling attempts, alignment error vs iteration) and a vision panel
(:func:`assemblykit.vision.plot_vision_panel`).

What the twin does at the mating (measured, seed003 connector): a press mates in one
attempt when the offset is inside clearance + chamfers (0.8 mm radially) and, with the
collection's default pin/hole friction 0.3, the pins often stick and slip in the holes once
an axis offset exceeds the 0.25 mm clearance (several attempts, occasional force spikes
above 40 N); at friction 0.1 such offsets mate at once. ``--friction`` sets it for a run
(the images do not depend on it). About 11 % of the §4.2 calibration errors fall inside
the 0.8 mm capture, and the 0.1 mm spiral reaches only 0.2 mm further in 10 attempts.

Rendering processes: the trials render (reference and deviation pairs), so they always run
in spawned processes started with ``MUJOCO_GL=egl`` when there is no display, and each
loads torch before it creates a GL context (:func:`prepare_render_process`). This process
never renders.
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
from assemblykit.control._mpcc_robot import (
    CALIBRATION_ERROR_MAX_MM,
    CALIBRATION_ERROR_MEAN_MM,
    MpccTwinRobot,
    draw_calibration_errors,
    half_normal_sigma_for_mean,
    mpcc_safety_limits,
    prepare_render_process,
)
from assemblykit.control._mpcc_strategy import (
    SPIRAL_DIRECTIONS,
    MpccAction,
    MpccAssembly,
    MpccEpisode,
    buckling_points,
    run_mpcc_strategy,
)
from assemblykit.control.safety import SafetyLimits
from assemblykit.control.trials import SAFETY_VIOLATIONS_DEFINITION, safety_counts
from assemblykit.errors import ConfigError, FormatError
from assemblykit.evaluate._stats import wilson_interval

__all__ = [
    "ALIGNER_FILE",
    "CALIBRATION_ERROR_MAX_MM",
    "CALIBRATION_ERROR_MEAN_MM",
    "SPIRAL_DIRECTIONS",
    "SUCCESS_AT",
    "MpccAction",
    "MpccAssembly",
    "MpccEpisode",
    "MpccTrialConfig",
    "MpccTwinRobot",
    "buckling_points",
    "draw_calibration_errors",
    "half_normal_sigma_for_mean",
    "load_mpcc_aligner",
    "prepare_render_process",
    "run_mpcc_strategy",
    "run_mpcc_trials",
    "summarise_mpcc_trials",
    "train_mpcc_aligner",
]

#: Buckling-attempt budgets of seed 003 Fig. 9 / Table 3.
SUCCESS_AT = (1, 5, 10)
#: Sidecar of a saved aligner: the collection config and target scale (model.json is
#: :func:`~assemblykit.models.save_siamese`'s).
ALIGNER_FILE = "aligner.json"
CALIBRATION_ONLY = "calibration-only"
ITERATIVE = "iterative-alignment"
# trial randomisation draws far from the collection's episodes (0, 1, ...)
_TRIAL_EPISODE_BASE = 2_000_000


# ---- the aligner ----------------------------------------------------------------------------


def train_mpcc_aligner(
    dataset_path: str | Path,
    spec: str,
    out: str | Path,
    *,
    quick: bool = True,
    seed: int = 0,
    device: str = "auto",
) -> dict[str, Any]:
    """Fit a DSNN spec from the model registry on a ``simulate mpcc`` dataset and save it.

    The 7:2:1 split of seed 003 §4.3.1 is drawn by episode (``groups``); the network fits on
    the training and validation parts (it holds its own validation share out) and is scored
    on the test part. ``out`` gets :func:`~assemblykit.models.save_siamese`'s files plus
    ``aligner.json`` (spec, the dataset's collection config and ``target_scale``, test
    mean absolute error per axis in mm), from which the trials rebuild the same scene.

    Returns
    -------
    dict
        The contents of ``aligner.json``.
    """
    from assemblykit.data import load_dataset, train_val_test_split
    from assemblykit.models._siamese import save_siamese
    from assemblykit.sim.mpcc import offsets_mm
    from assemblykit.tasks.bench import make_estimator

    ds = load_dataset(dataset_path)
    if ds.images is None or "target_scale" not in ds.meta or "config" not in ds.meta:
        raise FormatError(f"{dataset_path}: not an mpcc dataset (needs images, meta config and target_scale)")  # fmt: skip
    tr, va, te = train_val_test_split(len(ds), (7, 2, 1), groups=ds.groups, random_state=seed)
    fit_idx = np.sort(np.concatenate([tr, va]))
    if len(te) == 0:  # a tiny dataset: score on the fitted samples (said in the file)
        te = fit_idx
    est = make_estimator(spec, seed=seed, quick=quick, device=device)
    t0 = time.perf_counter()
    est.fit(ds.images[fit_idx], ds.targets[fit_idx])
    fit_s = time.perf_counter() - t0
    d_true = offsets_mm(ds)[te]
    m = float(ds.meta["target_scale"]["max_offset_mm"])
    d_pred = est.predict(ds.images[te]) * (2 * m) - m
    err = np.abs(d_pred - d_true)
    out = Path(out)
    save_siamese(est, out)
    info = {
        "spec": spec,
        "model": est.registry_name(),
        "quick": bool(quick),
        "seed": int(seed),
        "dataset": str(dataset_path),
        "dataset_config": ds.meta["config"],
        "target_scale": ds.meta["target_scale"],
        "n_fit": int(len(fit_idx)),
        "n_test": int(len(te)),
        "test_is_fit": bool(np.array_equal(te, fit_idx)),
        "test_mae_mm": err.mean(axis=0).tolist(),
        "test_max_mm": err.max(axis=0).tolist(),
        "fit_seconds": fit_s,
    }
    write_json(out / ALIGNER_FILE, json_safe(info))
    return info


def load_mpcc_aligner(run_dir: str | Path) -> tuple[Any, dict[str, Any]]:
    """The fitted DSNN and its ``aligner.json`` from a :func:`train_mpcc_aligner` directory."""
    from assemblykit._io import read_manifest
    from assemblykit.models._siamese import load_siamese

    run_dir = Path(run_dir)
    info = read_manifest(
        run_dir / ALIGNER_FILE, objects=("dataset_config", "target_scale"),
        written_by="train_mpcc_aligner",
    )  # fmt: skip
    return load_siamese(run_dir), info


# ---- trials ---------------------------------------------------------------------------------


@dataclasses.dataclass
class MpccTrialConfig(Config):
    """Closed-loop MPCC trials (``assemblykit assemble mpcc``).

    ``models``: aligner run directories (one ``iterative-alignment`` row each);
    ``calibration_only`` adds the RT18 baseline row. The scene is the first model's
    collection config (the default :class:`~assemblykit.sim.mpcc.MpccConfig` without one)
    updated with ``scene`` (MpccConfig fields, e.g. ``{"friction": 0.1}``: the images do not
    depend on friction, the mating does).
    Strategy settings are :class:`MpccAssembly`'s; force and step limits go to
    :class:`~assemblykit.control.safety.SafetyLimits`.

    The press defaults are the strategy's, 1 mm/s held under 8 N: at 2 mm/s and 10 N the
    twin's stick-slip presses gave single-sample impacts above the 40 N limit (1 of 60
    presses from aligned starts with the slip catch, 3 of 40 without; 19 of the 200 trials
    of each learned row in issue 6 ended in such a force stop), at 1 mm/s / 8 N none of 60
    passed 30 N. The slower press needs more time per buckling attempt: ``time_limit_s``
    is 60 s so that ``max_attempts``, not the clock, ends a search (at 40 s, 6 of 60 trials
    ran out of time after 4-8 attempts).
    """

    config_type: ClassVar[str] = "mpcc-trials"

    models: list[str] = dataclasses.field(default_factory=list)
    trials: int = 200
    seed: int = 0
    calibration_only: bool = True
    time_limit_s: float = 60.0
    max_force_n: float = 40.0
    max_step_mm: float = 2.0
    max_attempts: int = 10
    tolerance_mm: float = 0.8
    max_iterations: int = 7
    carry_state: bool = False
    block_force_n: float = 8.0
    press_speed_mm_s: float = 1.0
    ring_angle_deg: float = 90.0
    scene: dict[str, Any] = dataclasses.field(default_factory=dict)
    workers: int = 1
    out: str = "runs"

    def __post_init__(self) -> None:
        from assemblykit.sim.mpcc import MpccConfig

        o = "MpccTrialConfig"
        try:
            MpccConfig.from_dict(dict(self.scene))
        except ConfigError as exc:
            raise ConfigError(f"{o}.scene: {exc}") from None
        for name in ("trials", "workers", "max_attempts"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"{o}.{name} must be an int >= 1, got {v!r}")
        if isinstance(self.max_iterations, bool) or not isinstance(self.max_iterations, int) or self.max_iterations < 0:  # fmt: skip
            raise ConfigError(f"{o}.max_iterations must be an int >= 0, got {self.max_iterations!r}")  # fmt: skip
        for name in ("time_limit_s", "max_force_n", "max_step_mm", "tolerance_mm", "block_force_n", "press_speed_mm_s", "ring_angle_deg"):  # fmt: skip
            v = getattr(self, name)
            if (
                isinstance(v, bool)
                or not isinstance(v, (int, float))
                or not np.isfinite(v)
                or v <= 0
            ):
                raise ConfigError(f"{o}.{name} must be a number > 0, got {v!r}")
        self.models = [str(m) for m in self.models]
        if not self.models and not self.calibration_only:
            raise ConfigError(f"{o}: nothing to run (no models and calibration_only = false)")
        for m in self.models:
            if not (Path(m) / ALIGNER_FILE).is_file():
                raise ConfigError(f"{o}.models: {m}/{ALIGNER_FILE} not found (a directory written by train_mpcc_aligner)")  # fmt: skip


def _labels(models: list[str]) -> list[str]:
    """Row names: ``iterative-alignment[<registry name>]``, made unique by the directory."""
    names = []
    for m in models:
        try:
            name = json.loads((Path(m) / ALIGNER_FILE).read_text()).get("model") or Path(m).name
        except (OSError, ValueError):
            name = Path(m).name
        names.append(name)
    out = []
    for m, n in zip(models, names, strict=True):
        label = n if names.count(n) == 1 else f"{n}@{Path(m).name}"
        out.append(f"{ITERATIVE}[{label}]")
    return out


_ALIGNERS: dict[str, Any] = {}


def _scene(cfg_dict: dict[str, Any]) -> Any:
    """One compiled scene per worker (its GL contexts are reused across trials)."""
    from assemblykit.control._gl import worker_scene
    from assemblykit.sim.mpcc import MpccConfig, MpccScene

    return worker_scene(MpccScene, MpccConfig, cfg_dict)


def _aligner(path: str) -> tuple[Any, dict[str, Any]]:
    if path not in _ALIGNERS:
        import torch

        torch.set_num_threads(1)  # one trial per process: no oversubscription
        _ALIGNERS[path] = load_mpcc_aligner(path)
    return _ALIGNERS[path]


def _strategy(name: str, model: str | None, params: dict[str, Any]) -> MpccAssembly:
    from assemblykit.registry import STRATEGIES

    if model is None:
        return STRATEGIES.create(CALIBRATION_ONLY, **params)
    est, info = _aligner(model)
    m = float(info["target_scale"]["max_offset_mm"])
    return STRATEGIES.create(ITERATIVE, aligner=est, max_offset_mm=m, **params)


def _vision_frames(robot: MpccTwinRobot) -> dict[str, Any]:
    """What the vision panel shows, from the start state (cam_x)."""
    rgb, masks = robot.raw_frames()
    ref = np.transpose(robot.reference[:3], (1, 2, 0))
    return {"raw": rgb[0], "mask": masks[0], "reference": ref, "deviation": rgb[0]}


def _mpcc_trial(params: dict[str, Any]) -> list[dict[str, Any]]:
    """Every strategy on one start state (top level: picklable for worker processes)."""
    prepare_render_process()
    scene = _scene(params["scene"])
    limits = SafetyLimits(**params["limits"])
    out = []
    for name, model in zip(params["names"], params["models"], strict=True):
        strategy = _strategy(name, model, params["strategy"])
        robot = MpccTwinRobot(
            scene, episode=params["episode"], calibration_error_mm=tuple(params["error_mm"]),
            render=model is not None or params["panel"], seed=params["episode"],
        )  # fmt: skip
        t0 = time.perf_counter()
        res = run_mpcc_strategy(robot, strategy, limits=limits, time_limit_s=params["time_limit_s"])
        row = res.to_dict()
        row.update(
            strategy=name,
            trial=params["trial"],
            episode=params["episode"],
            calibration_error_mm=list(params["error_mm"]),
            wall_seconds=time.perf_counter() - t0,
        )
        if params["panel"] and not out:
            row["vision_frames"] = _vision_frames(robot)
        out.append(row)
    return out


def summarise_mpcc_trials(
    rows: list[dict[str, Any]],
    strategies: list[str],
    *,
    budgets: tuple[int, ...] = SUCCESS_AT,
    tolerance_mm: float = 0.8,
    max_force_n: float = 40.0,
) -> dict[str, dict[str, Any]]:
    """Per strategy: ``success_at`` (Wilson CIs), errors after alignment, safety, times."""
    out: dict[str, dict[str, Any]] = {}
    for name in strategies:
        mine = [r for r in rows if r["strategy"] == name]
        n = len(mine)
        ok = [r for r in mine if r["success"]]
        success_at = {}
        for k in budgets:
            s = sum(1 for r in ok if r["attempts"] <= k)
            success_at[str(k)] = {
                "rate": s / n if n else None,
                "ci95": wilson_interval(s, n),
                "successes": s,
            }
        aligned = np.array(
            [r["aligned_offset_mm"] for r in mine if r["aligned_offset_mm"] is not None]
        )
        start = np.array([r["start_offset_mm"] for r in mine])
        iters = [r["iterations"] for r in mine]
        lat = [v for r in mine for v in r["latency_s"]]
        out[name] = {
            "trials": n,
            "successes": len(ok),
            "success_rate": len(ok) / n if n else None,
            "success_rate_ci95": wilson_interval(len(ok), n),
            "success_at": success_at,
            "ci_method": "Wilson score",
            "mean_abs_error_mm": np.abs(aligned).mean(axis=0).tolist() if len(aligned) else None,
            "max_abs_error_mm": np.abs(aligned).max(axis=0).tolist() if len(aligned) else None,
            "within_tolerance": float(np.mean(np.all(np.abs(aligned) <= tolerance_mm, axis=1))) if len(aligned) else None,
            "start_mean_abs_error_mm": np.abs(start).mean(axis=0).tolist() if len(start) else None,
            "mean_iterations": float(np.mean(iters)) if iters else None,
            "mean_attempts_successful": float(np.mean([r["attempts"] for r in ok])) if ok else None,
            "median_seconds_successful": float(np.median([r["seconds"] for r in ok])) if ok else None,
            "peak_force_max": float(max(r["peak_force"] for r in mine)) if mine else None,
            "peak_force_median": float(np.median([r["peak_force"] for r in mine])) if mine else None,
            **safety_counts(mine, max_force_n),
            "status_counts": {s: sum(r["status"] == s for r in mine) for s in ("success", "blocked", "time_limit", "safety")},
            "cycle_latency_p50_ms": float(np.percentile(lat, 50) * 1e3) if lat else None,
        }  # fmt: skip
    return out


def run_mpcc_trials(
    cfg: MpccTrialConfig,
    *,
    ray_address: str | None = None,
    progress: bool = True,
    run_dir: str | Path | None = None,
) -> dict[str, Any]:
    """Run the MPCC trials ``cfg`` describes; returns (and saves as metrics.json) the summary.

    The JSON's top-level ``success_at``, ``mean_abs_error_mm`` and ``safety_violations`` are
    dicts strategy -> value (module docstring); ``strategies`` holds the full summaries.
    """

    from assemblykit._resume import content_digest
    from assemblykit.control.trials import TRIAL_KEY_DROP
    from assemblykit.sim.mpcc import MpccConfig, ensure_offscreen_gl
    from assemblykit.sim.record import run_episodes, simulator_versions
    from assemblykit.tasks.bench import open_run

    if cfg.models:
        scene_d = json.loads((Path(cfg.models[0]) / ALIGNER_FILE).read_text())["dataset_config"]
    else:
        scene_d = MpccConfig().to_dict()
    scene_d = MpccConfig.from_dict({**scene_d, **cfg.scene}).to_dict()
    names = _labels(cfg.models) + ([CALIBRATION_ONLY] if cfg.calibration_only else [])
    models: list[str | None] = [*cfg.models] + ([None] if cfg.calibration_only else [])
    errors = draw_calibration_errors(cfg.trials, np.random.SeedSequence([cfg.seed, 3]))
    limits = mpcc_safety_limits(cfg.max_force_n, cfg.max_step_mm).to_dict()
    strategy = {
        "tolerance_mm": cfg.tolerance_mm, "max_iterations": cfg.max_iterations,
        "carry_state": cfg.carry_state, "max_attempts": cfg.max_attempts,
        "block_force_n": cfg.block_force_n, "press_speed_mm_s": cfg.press_speed_mm_s,
        "ring_angle_deg": cfg.ring_angle_deg,
    }  # fmt: skip
    params = [
        {
            "scene": scene_d,
            "names": names,
            "models": models,
            "trial": i,
            "episode": _TRIAL_EPISODE_BASE + cfg.seed * 10_000 + i,
            "error_mm": errors[i].tolist(),
            "limits": limits,
            "strategy": strategy,
            "time_limit_s": cfg.time_limit_s,
            "panel": i == 0,
        }  # fmt: skip
        for i in range(cfg.trials)
    ]
    run, journal = open_run(
        cfg, "assemble-mpcc", run_dir, total=len(params), what="trials", drop=TRIAL_KEY_DROP,
        extra={"scene": scene_d, "simulator": simulator_versions(),
               "models": {str(m): content_digest(m) for m in cfg.models}},
    )  # fmt: skip
    with journal.interruptible(late="complete"):
        run.mkdir(parents=True, exist_ok=True)
        cfg.to_toml(run / "config.toml")
        t0 = time.perf_counter()
        ensure_offscreen_gl()  # inherited by the spawned processes; this one never renders
        results = run_episodes(
            _mpcc_trial, params, keys=[f"trial{i:06d}" for i in range(len(params))],
            workers=cfg.workers, ray_address=ray_address, progress=progress,
            description="mpcc trials", journal=journal, isolate=True,
        )  # fmt: skip
        rows = [r for trial in results for r in trial]
        frames = next((r.pop("vision_frames") for r in rows if "vision_frames" in r), None)
        flat = [
            {k: v for k, v in r.items() if k not in ("alignment", "latency_s", "safety_events")}
            for r in rows
        ]
        write_csv(run / "results.csv", flat)
        summary = summarise_mpcc_trials(
            rows, names, tolerance_mm=cfg.tolerance_mm, max_force_n=cfg.max_force_n
        )
        sig = [half_normal_sigma_for_mean(m) for m in CALIBRATION_ERROR_MEAN_MM]
        doc = json_safe(
            {
                "task": "mpcc",
                "models": list(cfg.models),
                "trials": cfg.trials,
                "seed": cfg.seed,
                "scene": {
                    k: scene_d[k] for k in ("connector", "height", "width", "hover_mm", "friction")
                },
                "calibration_error": {
                    "paper_mean_abs_mm": list(CALIBRATION_ERROR_MEAN_MM),
                    "distribution": "per axis: min(|N(0, sigma^2)|, 2.6 mm) with a random sign",
                    "sigma_mm": sig,
                    "drawn_mean_abs_mm": np.abs(errors).mean(axis=0).tolist(),
                },
                "safety_limits": limits,
                "strategy_params": strategy,
                "ci_method": "Wilson score interval, 95 %",
                "strategies": summary,
                "success_at": {s: summary[s]["success_at"] for s in names},
                "mean_abs_error_mm": {s: summary[s]["mean_abs_error_mm"] for s in names},
                "safety_violations": {s: summary[s]["safety_violations"] for s in names},
                "safety_stops": {s: summary[s]["safety_stops"] for s in names},
                "safety_violations_definition": SAFETY_VIOLATIONS_DEFINITION,
                "wall_seconds": time.perf_counter() - t0,
                "run_dir": str(run),
            }
        )
        write_json(run / "metrics.json", doc)
        write_json(
            run / "alignment.json",
            json_safe([{"strategy": r["strategy"], "trial": r["trial"], "steps": r["alignment"]} for r in rows if r["alignment"]]),
        )  # fmt: skip
        from assemblykit.control._mpcc_report import write_mpcc_report

        write_mpcc_report(run, doc, rows, names, frames, cfg)
        journal.finish()
    return doc

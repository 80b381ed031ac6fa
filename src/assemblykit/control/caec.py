"""Closed-loop CAEC assembly on the twin (seed 002): robot, servo, trials, model training.

``assemblykit assemble caec --model RUN_DIR [--model ...] --trials N --runs 10`` runs
:func:`run_caec_trials`: ``runs`` runs of ``trials`` start states each; a start state is a
trial episode of the twin — its randomisation draw and the 6-DoF posture disturbance and
in-grasp kick of :func:`assemblykit.sim.caec.caec_draw` (seed 002 §4.2, the collection's
distribution; the scene's ``max_position_mm`` / ``max_rotation_deg`` set it) — and every
strategy runs from the same states:

- ``caec-servo`` with each ``--model`` (a directory written by :func:`train_caec_model`):
  the 125 Hz servo of seed 002 §3.4 / §4.4.3 / Algorithm 1, then buckling iterations with
  re-servo (:class:`CaecAssembly`); the **first** ``--model`` is the proposed one;
- ``caec-calibration-only``: the calibrated placement pressed as it is (no vision, no touch).

Per strategy the summary gives ``success_at`` — the share of a run's trials assembled
(mated, no safety stop) within 1, 5 and 10 buckling iterations, as mean and std over the
runs (seed 002 Fig. 10), with the pooled rate and its Wilson interval beside — the two-sample
t-tests (``scipy.stats.ttest_ind``, equal variances, as §4.4.3's "two-sample t-tests ...
across 10 experimental runs") of the proposed model's per-run rates against each baseline's
per iteration budget, ``safety_violations`` and the mean |true deviation| per axis when the
first press starts. The run directory holds ``config.toml``, ``metrics.json``,
``results.csv``, ``report.md`` / ``report.html``, ``success_curves.png`` (error bars: std
over runs), ``gates.png`` (g_v, g_h of the proposed model over run 0 / trial 0, servo and
press, with the contact force: the proposed model's ``gates`` on the trial's observation
sequence) and ``tactile.png`` (raw and Kalman-filtered taxels at that trial's largest
contact force).

The reference at run time: the observation's "ref" channels (camera pair and tactile image)
are taken once per trial at the target pose with the nominal grasp — in a cell, the pose and
images taught once for the receptacle, as seed 003 §3.2.1's standard image; in the twin, the
scene is posed there before the disturbed start — the same "ref" the dataset holds.

Rendering: the trials render in spawned processes (``MUJOCO_GL=egl`` when headless, torch
loaded before the GL context, :func:`~assemblykit.control._mpcc_robot.prepare_render_process`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from assemblykit._io import json_safe, write_csv, write_json
from assemblykit.config import Config
from assemblykit.control._caec_robot import (
    CAEC_SAFETY_KINDS,
    CYCLE_S,
    CaecTwinRobot,
    PoseSafeRobot,
    PoseSafetyLimits,
)
from assemblykit.control._caec_strategy import (
    CaecAction,
    CaecAssembly,
    CaecEpisode,
    converged,
    run_caec_strategy,
    servo_increment,
)
from assemblykit.control.trials import SAFETY_VIOLATIONS_DEFINITION, safety_counts
from assemblykit.errors import ConfigError, FormatError
from assemblykit.evaluate._stats import wilson_interval

__all__ = [
    "MODEL_FILE",
    "SUCCESS_AT",
    "CaecAction",
    "CaecAssembly",
    "CaecEpisode",
    "CaecTrialConfig",
    "PoseSafeRobot",
    "PoseSafetyLimits",
    "converged",
    "CaecTwinRobot",
    "load_caec_model",
    "run_caec_strategy",
    "run_caec_trials",
    "servo_increment",
    "summarise_caec_trials",
    "train_caec_model",
    "two_sample_tests",
]

#: Buckling-iteration budgets of seed 002 §4.4.3 / Fig. 10.
SUCCESS_AT = (1, 5, 10)
#: Sidecar of a saved model: spec, the dataset's collection config, test errors.
MODEL_FILE = "caec_model.json"
SERVO = "caec-servo"
CALIBRATION_ONLY = "caec-calibration-only"
_TRIAL_EPISODE_BASE = 3_000_000
#: Male-on-female |F| above this marks the start of contact in the gate figure [N].
CONTACT_FORCE_N = 0.5


# ---- the model ------------------------------------------------------------------------------


def train_caec_model(
    dataset_path: str | Path,
    spec: str,
    out: str | Path,
    *,
    quick: bool = True,
    seed: int = 0,
    device: str = "auto",
) -> dict[str, Any]:
    """Fit a model spec from the registry on a ``simulate caec`` dataset and save it.

    The 7:2:1 split of seed 002 §4.4.1 is drawn by episode (``groups``); the network fits
    on the training and validation parts with ``sequence_ids`` = the episodes (the BiLSTM
    runs over each alignment sequence) and is scored on the test part. Within the fit part
    the estimator holds out its own ``valid_fraction`` of the episodes for early stopping
    (0.2 by default: 72:18:10 in all; ``valid_fraction=0.2222`` gives 7:2:1 exactly). ``out`` gets the
    model's files plus ``caec_model.json`` (spec, the dataset's CaecConfig, test mean
    absolute error per axis in the target units), from which the trials rebuild the scene.

    Returns
    -------
    dict
        The contents of ``caec_model.json``.
    """
    from assemblykit.data import load_dataset, train_val_test_split
    from assemblykit.models._hvdssn import HVDSSNRegressor, save_hvdssn
    from assemblykit.tasks.bench import make_estimator

    ds = load_dataset(dataset_path)
    if ds.images is None or ds.targets is None or "caec" not in ds.meta:
        raise FormatError(f"{dataset_path}: not a caec dataset (needs images, targets and meta['caec'])")  # fmt: skip
    if ds.images.shape[1] != 18 or ds.targets.shape[1] != 6:
        raise FormatError(f"{dataset_path}: images must have 18 channels and targets 6, got {ds.images.shape[1]} and {ds.targets.shape[1]}")  # fmt: skip
    groups = ds.groups if ds.groups is not None else np.arange(len(ds))
    tr, va, te = train_val_test_split(len(ds), (7, 2, 1), groups=groups, random_state=seed)
    fit_idx = np.sort(np.concatenate([tr, va]))
    te = np.sort(te)
    if len(te) == 0:  # a tiny dataset: score on the fitted samples (said in the file)
        te = fit_idx
    est = make_estimator(spec, seed=seed, quick=quick, device=device)
    if not isinstance(est, HVDSSNRegressor):
        raise ConfigError(f"{spec!r}: the caec servo needs an HV-DSSN family model (hvdssn, hv-*, dssn-*), got {type(est).__name__}")  # fmt: skip
    t0 = time.perf_counter()
    est.fit(ds.images[fit_idx], ds.targets[fit_idx], sequence_ids=groups[fit_idx])
    fit_s = time.perf_counter() - t0
    pred = est.predict(ds.images[te], sequence_ids=groups[te])
    err = np.abs(np.asarray(pred, dtype=float) - ds.targets[te])
    out = Path(out)
    save_hvdssn(est, out)
    info = {
        "spec": spec,
        "model": est.registry_name(),
        "quick": bool(quick),
        "seed": int(seed),
        "dataset": str(dataset_path),
        "dataset_config": ds.meta["caec"],
        "target_names": list(ds.target_names),
        "target_units": list(ds.target_units),
        "n_fit": int(len(fit_idx)),
        "n_test": int(len(te)),
        "test_is_fit": bool(np.array_equal(te, fit_idx)),
        "test_mae": err.mean(axis=0).tolist(),
        "fit_seconds": fit_s,
    }
    write_json(out / MODEL_FILE, json_safe(info))
    return info


def load_caec_model(run_dir: str | Path) -> tuple[Any, dict[str, Any]]:
    """The fitted model and its ``caec_model.json`` from a :func:`train_caec_model` directory."""
    from assemblykit._io import read_manifest
    from assemblykit.models._hvdssn import load_hvdssn

    run_dir = Path(run_dir)
    info = read_manifest(
        run_dir / MODEL_FILE, objects=("dataset_config",), written_by="train_caec_model"
    )
    return load_hvdssn(run_dir), info


# ---- trials ---------------------------------------------------------------------------------


@dataclasses.dataclass
class CaecTrialConfig(Config):
    """Closed-loop CAEC trials (``assemblykit assemble caec``).

    ``models``: run directories of :func:`train_caec_model` (one ``caec-servo`` row each; the
    first is the proposed model of the t-tests); ``calibration_only`` adds the baseline row.
    ``trials`` start states per run, ``runs`` runs (success_at mean and std over runs). The
    scene is the first model's collection config (the default CaecConfig without one)
    updated with ``scene``. Servo and press settings are :class:`CaecAssembly`'s; the step and
    speed limits also go to :class:`PoseSafetyLimits`.
    """

    config_type: ClassVar[str] = "caec-trials"

    models: list[str] = dataclasses.field(default_factory=list)
    trials: int = 100
    runs: int = 10
    seed: int = 0
    calibration_only: bool = True
    time_limit_s: float = 20.0
    max_force_n: float = 40.0
    max_step_mm: float = 0.5
    max_rot_step_rad: float = 0.1
    max_speed_mm_s: float = 10.0
    max_rot_speed_rad_s: float = 1.5
    damping_mm: float = 2.5
    damping_deg: float = 30.0
    stop_position_mm: float = 0.5
    stop_rotation_deg: float = 0.3
    max_cycles: int = 250
    reservo_cycles: int = 125
    max_attempts: int = 10
    block_force_n: float = 3.0
    press_speed_mm_s: float = 2.0
    spiral_step_mm: float = 0.1
    scene: dict[str, Any] = dataclasses.field(default_factory=dict)
    workers: int = 1
    out: str = "runs"

    def __post_init__(self) -> None:
        o = "CaecTrialConfig"
        for name in ("trials", "runs", "workers", "max_attempts"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"{o}.{name} must be an int >= 1, got {v!r}")
        for name in ("max_cycles", "reservo_cycles"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ConfigError(f"{o}.{name} must be an int >= 0, got {v!r}")
        for name in ("time_limit_s", "max_force_n", "max_step_mm", "max_rot_step_rad", "max_speed_mm_s", "max_rot_speed_rad_s", "damping_mm", "damping_deg", "stop_position_mm", "stop_rotation_deg", "block_force_n", "press_speed_mm_s"):  # fmt: skip
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):  # fmt: skip
                raise ConfigError(f"{o}.{name} must be a number > 0, got {v!r}")
        if isinstance(self.spiral_step_mm, bool) or not isinstance(self.spiral_step_mm, (int, float)) or not self.spiral_step_mm >= 0:  # fmt: skip
            raise ConfigError(f"{o}.spiral_step_mm must be a number >= 0, got {self.spiral_step_mm!r}")  # fmt: skip
        if not isinstance(self.scene, dict):
            raise ConfigError(f"{o}.scene must be a table of CaecConfig fields, got {self.scene!r}")
        self.models = [str(m) for m in self.models]
        if not self.models and not self.calibration_only:
            raise ConfigError(f"{o}: nothing to run (no models and calibration_only = false)")
        for m in self.models:
            if not (Path(m) / MODEL_FILE).is_file():
                raise ConfigError(f"{o}.models: {m}/{MODEL_FILE} not found (a directory written by train_caec_model)")  # fmt: skip

    def limits(self) -> PoseSafetyLimits:
        return PoseSafetyLimits(
            max_force_n=self.max_force_n, max_step_mm=self.max_step_mm,
            max_rot_step_rad=self.max_rot_step_rad, max_speed_mm_s=self.max_speed_mm_s,
            max_rot_speed_rad_s=self.max_rot_speed_rad_s, cycle_s=CYCLE_S,
            workspace_mm=((-15.0, 15.0), (-15.0, 15.0), (-25.0, 15.0)),
        )  # fmt: skip

    def strategy_params(self) -> dict[str, Any]:
        names = ("max_step_mm", "max_rot_step_rad", "max_speed_mm_s", "max_rot_speed_rad_s",
                 "damping_mm", "damping_deg", "stop_position_mm", "stop_rotation_deg",
                 "max_cycles", "reservo_cycles", "max_attempts", "block_force_n",
                 "press_speed_mm_s", "spiral_step_mm")  # fmt: skip
        return {n: getattr(self, n) for n in names}


def _labels(models: list[str]) -> list[str]:
    """Row names ``caec-servo[<registry name>]``, made unique by the directory."""
    names = []
    for m in models:
        try:
            names.append(
                json.loads((Path(m) / MODEL_FILE).read_text()).get("model") or Path(m).name
            )
        except (OSError, ValueError):
            names.append(Path(m).name)
    return [
        f"{SERVO}[{n if names.count(n) == 1 else f'{n}@{Path(m).name}'}]"
        for m, n in zip(models, names, strict=True)
    ]


def two_sample_tests(
    proposed: dict[str, list[float]], baseline: dict[str, list[float]]
) -> dict[str, dict[str, Any]]:
    """``scipy.stats.ttest_ind`` of per-run success rates, per iteration budget.

    Two runs or fewer per side, or no variance on either side (all runs equal), give
    ``p_value = None`` with the reason in ``note``.
    """
    import warnings

    from scipy import stats

    out = {}
    for k, a in proposed.items():
        a, b = np.asarray(a, float), np.asarray(baseline[k], float)
        res: dict[str, Any] = {"mean_difference": float(a.mean() - b.mean()), "n": [len(a), len(b)]}
        if len(a) < 2 or len(b) < 2:
            res.update(statistic=None, p_value=None, note="fewer than 2 runs")
        elif a.std() == 0 and b.std() == 0:
            note = "identical constant rates" if a[0] == b[0] else "constant rates on both sides"
            res.update(statistic=None, p_value=None if a[0] == b[0] else 0.0, note=note)
        else:
            with warnings.catch_warnings():  # one constant side: scipy warns of precision
                warnings.simplefilter("ignore", RuntimeWarning)
                t = stats.ttest_ind(a, b, equal_var=True)
            res.update(statistic=float(t.statistic), p_value=float(t.pvalue))
        out[k] = res
    return out


def summarise_caec_trials(
    rows: list[dict[str, Any]],
    strategies: list[str],
    runs: int,
    *,
    budgets: tuple[int, ...] = SUCCESS_AT,
    max_force_n: float = 40.0,
) -> dict[str, dict[str, Any]]:
    """Per strategy: ``success_at`` (mean/std over runs, pooled Wilson CI), errors, safety."""
    out: dict[str, dict[str, Any]] = {}
    for name in strategies:
        mine = [r for r in rows if r["strategy"] == name]
        n = len(mine)
        ok = [r for r in mine if r["success"]]
        success_at = {}
        for k in budgets:
            per_run = []
            for run in range(runs):
                rr = [r for r in mine if r["run"] == run]
                per_run.append(sum(r["success"] and r["attempts"] <= k for r in rr) / len(rr) if rr else float("nan"))  # fmt: skip
            s = sum(1 for r in ok if r["attempts"] <= k)
            pr = np.asarray(per_run, float)
            success_at[str(k)] = {
                "mean": float(np.nanmean(pr)),
                "std": float(np.nanstd(pr, ddof=1)) if np.isfinite(pr).sum() > 1 else None,
                "per_run": per_run,
                "rate": s / n if n else None,
                "ci95": wilson_interval(s, n),
                "successes": s,
            }
        aligned = np.array([r["aligned_deviation"] for r in mine if r["aligned_deviation"] is not None])  # fmt: skip
        start = np.array([r["start_deviation"] for r in mine])
        servos = [sr for r in mine for sr in r["servo_runs"]]
        lat = [v for r in mine for v in r["latency_s"]]
        out[name] = {
            "trials": n,
            "runs": runs,
            "successes": len(ok),
            "success_rate": len(ok) / n if n else None,
            "success_at": success_at,
            "ci_method": "mean and std (ddof=1) over runs; pooled rate with a Wilson 95 % interval",
            "mean_abs_error": np.abs(aligned).mean(axis=0).tolist() if len(aligned) else None,
            "mean_abs_error_units": ["mm", "mm", "mm", "deg", "deg", "deg"],
            "start_mean_abs_error": np.abs(start).mean(axis=0).tolist() if len(start) else None,
            "mean_servo_cycles": float(np.mean([r["servo_cycles"] for r in mine])) if mine else None,
            "servo_converged_share": float(np.mean([s["converged"] for s in servos])) if servos else None,
            "mean_attempts_successful": float(np.mean([r["attempts"] for r in ok])) if ok else None,
            "median_seconds_successful": float(np.median([r["seconds"] for r in ok])) if ok else None,
            "peak_force_max": float(max(r["peak_force"] for r in mine)) if mine else None,
            "peak_force_median": float(np.median([r["peak_force"] for r in mine])) if mine else None,
            **safety_counts(mine, max_force_n, CAEC_SAFETY_KINDS),
            "status_counts": {s: sum(r["status"] == s for r in mine) for s in ("success", "blocked", "time_limit", "safety", "false_mate")},
            "servo_cycle_latency_p50_ms": float(np.percentile(lat, 50) * 1e3) if lat else None,
            "servo_cycle_latency_p99_ms": float(np.percentile(lat, 99) * 1e3) if lat else None,
        }  # fmt: skip
    return out


_MODELS: dict[str, Any] = {}


def _scene(cfg_dict: dict[str, Any]) -> Any:
    """One compiled scene per worker (its GL contexts are reused across trials)."""
    from assemblykit.control._gl import worker_scene
    from assemblykit.sim.caec import CaecConfig, CaecScene

    return worker_scene(CaecScene, CaecConfig, cfg_dict)


def _model(path: str) -> Any:
    if path not in _MODELS:
        import torch

        torch.set_num_threads(1)  # one trial per process: no oversubscription
        _MODELS[path] = load_caec_model(path)[0]
    return _MODELS[path]


def _gate_record(rec: dict[str, Any], model: Any) -> dict[str, Any]:
    """The model's gates over the trial's observations, and when contact began."""
    obs = np.stack(rec.pop("obs"))
    g = np.asarray(model.gates(obs, sequence_ids=np.zeros(len(obs), np.int64)), dtype=float)
    force = np.asarray(rec["force"])
    touch = np.nonzero(force > CONTACT_FORCE_N)[0]
    rec["gates"] = g.tolist()
    rec["contact_t"] = float(rec["t"][touch[0]]) if len(touch) else None
    if len(touch) and touch[0] > 0:
        before, after = g[: touch[0]], g[touch[0] :]
        rec["gate_shift"] = {
            "g_v_before": float(before[:, 0].mean()), "g_h_before": float(before[:, 1].mean()),
            "g_v_after": float(after[:, 0].mean()), "g_h_after": float(after[:, 1].mean()),
        }  # fmt: skip
    return rec


def _caec_trial(params: dict[str, Any]) -> list[dict[str, Any]]:
    """Every strategy on one start state (top level: picklable for worker processes)."""
    from assemblykit.control._mpcc_robot import prepare_render_process
    from assemblykit.registry import STRATEGIES

    prepare_render_process()
    scene = _scene(params["scene"])
    limits = PoseSafetyLimits(**params["limits"])
    out = []
    for j, (name, model) in enumerate(zip(params["names"], params["models"], strict=True)):
        est = _model(model) if model is not None else None
        strategy = (STRATEGIES.create(SERVO, model=est, **params["strategy"]) if est is not None
                    else STRATEGIES.create(CALIBRATION_ONLY, **params["strategy"]))  # fmt: skip
        record = bool(params["record"] and j == 0 and est is not None)
        robot = CaecTwinRobot(scene, episode=params["episode"], render=est is not None)
        t0 = time.perf_counter()
        res = run_caec_strategy(robot, strategy, limits=limits, time_limit_s=params["time_limit_s"], record=record)  # fmt: skip
        row = res.to_dict()
        rec = row.pop("recording")
        if rec is not None:
            rec = _gate_record(rec, est) if callable(getattr(est, "gates", None)) else {k: v for k, v in rec.items() if k != "obs"}  # fmt: skip
            rec["strategy"] = name
            row["recording"] = json_safe(rec)
        row.update(
            strategy=name, run=params["run"], trial=params["trial"], episode=params["episode"],
            wall_seconds=time.perf_counter() - t0,
        )  # fmt: skip
        out.append(row)
    return out


def _press_geometry(scene_d: dict[str, Any]) -> dict[str, float]:
    """Strategy parameters from the scene: the target pose has the probes ``engage_mm`` in
    the holes, so the press starts at once (``approach_mm`` = ``slow_mm`` = 0.5 mm); a
    descent to 2.5 mm past :data:`~assemblykit.sim.caec.MATE_DEPTH_MM` (the twin's mated
    depth, 1 mm) counts as mated, margin for the servo's z error (the press starts from
    where the servo believes the target is; measured: 1.2 mm high with a 1-epoch model
    made a 1.5 mm margin fall short). The twin's ``mated()`` has the last word
    (``false_mate``)."""
    from assemblykit.sim.caec import MATE_DEPTH_MM

    return {
        "approach_mm": 0.5,
        "slow_mm": 0.5,
        "mate_drop_mm": max(0.5, MATE_DEPTH_MM - float(scene_d["engage_mm"]) + 2.5),
    }


def run_caec_trials(
    cfg: CaecTrialConfig,
    *,
    ray_address: str | None = None,
    progress: bool = True,
    run_dir: str | Path | None = None,
) -> dict[str, Any]:
    """Run the CAEC trials ``cfg`` describes; returns (and saves as metrics.json) the summary.

    Top-level ``success_at``, ``p_values``, ``mean_abs_error`` and ``safety_violations`` are
    dicts keyed by strategy (``p_values`` by baseline); ``strategies`` holds the summaries.
    """

    from assemblykit._resume import content_digest
    from assemblykit.control._caec_report import (
        plot_success_curves,
        success_curves,
        write_caec_report,
    )
    from assemblykit.control.trials import TRIAL_KEY_DROP
    from assemblykit.sim.caec import CaecConfig
    from assemblykit.sim.mpcc import ensure_offscreen_gl
    from assemblykit.sim.record import run_episodes, simulator_versions
    from assemblykit.tasks.bench import open_run

    if cfg.models:
        scene_d = json.loads((Path(cfg.models[0]) / MODEL_FILE).read_text())["dataset_config"]
    else:
        scene_d = CaecConfig().to_dict()
    try:
        scene_d = CaecConfig.from_dict({**scene_d, **cfg.scene}).to_dict()
    except ConfigError as exc:
        raise ConfigError(f"CaecTrialConfig.scene: {exc}") from None
    names = _labels(cfg.models) + ([CALIBRATION_ONLY] if cfg.calibration_only else [])
    models: list[str | None] = [*cfg.models] + ([None] if cfg.calibration_only else [])
    limits = cfg.limits().to_dict()
    strategy = {**cfg.strategy_params(), **_press_geometry(scene_d)}
    params = []
    for run in range(cfg.runs):
        for i in range(cfg.trials):
            params.append({
                "scene": scene_d, "names": names, "models": models, "run": run, "trial": i,
                "episode": _TRIAL_EPISODE_BASE + cfg.seed * 100_000 + run * 1000 + i,
                "limits": limits, "strategy": strategy, "time_limit_s": cfg.time_limit_s,
                "record": run == 0 and i == 0,
            })  # fmt: skip
    run_path, journal = open_run(
        cfg, "assemble-caec", run_dir, total=len(params), what="trials", drop=TRIAL_KEY_DROP,
        extra={"scene": scene_d, "simulator": simulator_versions(),
               "models": {str(m): content_digest(m) for m in cfg.models}},
    )  # fmt: skip
    with journal.interruptible(late="complete"):
        run_path.mkdir(parents=True, exist_ok=True)
        cfg.to_toml(run_path / "config.toml")
        t0 = time.perf_counter()
        ensure_offscreen_gl()  # inherited by the spawned processes; this one never renders
        results = run_episodes(
            _caec_trial, params, keys=[f"trial{i:06d}" for i in range(len(params))],
            workers=cfg.workers, ray_address=ray_address, progress=progress,
            description="caec trials", journal=journal, isolate=True,
        )  # fmt: skip
        rows = [r for trial in results for r in trial]
        recording = next((r.pop("recording") for r in rows if "recording" in r), None)
        flat = [
            {k: v for k, v in r.items() if k not in ("alignment", "latency_s", "safety_events", "servo_runs")}
            for r in rows
        ]  # fmt: skip
        write_csv(run_path / "results.csv", flat)
        summary = summarise_caec_trials(rows, names, cfg.runs, max_force_n=cfg.max_force_n)
        proposed = names[0] if cfg.models else None
        p_values = {}
        if proposed is not None:
            mine = {k: v["per_run"] for k, v in summary[proposed]["success_at"].items()}
            for b in names[1:]:
                p_values[b] = two_sample_tests(mine, {k: v["per_run"] for k, v in summary[b]["success_at"].items()})  # fmt: skip
        doc = json_safe(
            {
                "task": "caec",
                "models": list(cfg.models),
                "trials": cfg.trials,
                "runs": cfg.runs,
                "seed": cfg.seed,
                "scene": scene_d,
                "disturbance": {
                    "position": f"|e| uniform in [0, {scene_d['max_position_mm']}] mm, uniform 3-D direction",
                    "rotation": f"roll, pitch, yaw each uniform in ±{scene_d['max_rotation_deg']} deg",
                    "grasp_kick": f"±{scene_d['grasp_kick_mm']} mm (pad plane), ±{scene_d['grasp_kick_deg']} deg",
                    "draw": "assemblykit.sim.caec.caec_draw(scene config, episode)",
                },
                "safety_limits": limits,
                "strategy_params": strategy,
                "proposed": proposed,
                "test": "scipy.stats.ttest_ind (two-sample, equal variances) of per-run success rates",
                "strategies": summary,
                "success_at": {s: summary[s]["success_at"] for s in names},
                "p_values": p_values,
                "mean_abs_error": {s: summary[s]["mean_abs_error"] for s in names},
                "safety_violations": {s: summary[s]["safety_violations"] for s in names},
                "safety_stops": {s: summary[s]["safety_stops"] for s in names},
                "safety_violations_definition": SAFETY_VIOLATIONS_DEFINITION,
                "gate_shift": recording.get("gate_shift") if recording else None,
                "wall_seconds": time.perf_counter() - t0,
                "run_dir": str(run_path),
            }
        )
        curves = success_curves(rows, names, cfg.runs, cfg.max_attempts)
        plot_success_curves(curves, run_path / "success_curves.png")
        write_json(run_path / "metrics.json", doc)
        write_json(
            run_path / "alignment.json",
            json_safe([{"strategy": r["strategy"], "run": r["run"], "trial": r["trial"], "steps": r["alignment"]} for r in rows if r["alignment"]]),
        )  # fmt: skip
        if recording is not None:
            write_json(run_path / "recording.json", recording)
        write_caec_report(run_path, doc, rows, names, recording, cfg)
        journal.finish()
    return doc

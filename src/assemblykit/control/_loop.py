"""The control loop: observe, select an action, command it through the safety layer."""

from __future__ import annotations

import time as _time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from assemblykit.control.safety import SafeRobot, SafetyLimits
from assemblykit.errors import ConfigError, SafetyError

__all__ = ["EpisodeResult", "observe", "run_strategy"]

PHASE_CODES = {"approach": 0, "search": 1, "insert": 2, "done": 3, "blocked": 4}


def observe(robot: Any, history_samples: int = 0) -> dict[str, Any]:
    """The observation dict the strategies read (see :mod:`assemblykit.control.strategies`)."""
    tau_ext, tau_in = robot.joint_torques()
    return {
        "time": float(robot.time()),
        "pose": np.asarray(robot.pose(), dtype=float),
        "wrench": np.asarray(robot.wrench(), dtype=float),
        "tau_ext": np.asarray(tau_ext, dtype=float),
        "tau_in": np.asarray(tau_in, dtype=float),
        "history": robot.history(history_samples) if history_samples > 0 else None,
        "channel_names": tuple(robot.channel_names),
    }


@dataclass
class EpisodeResult:
    """What one run of a strategy on one start state gave.

    ``status`` is ``"success"``, ``"blocked"`` (the strategy ended without success, e.g.
    an insert that stalled), ``"time_limit"``, ``"step_limit"`` or ``"safety"``;
    ``seconds`` and ``steps`` (control cycles) count from the first cycle; ``peak_force``
    is the largest ``|F|`` at any sensor sample [N]; ``safety_events`` lists the
    violations; ``latency_s`` the wall time of each predict-and-command step; ``trace``
    (with ``record=True``) per-cycle time, TCP x, y, z [mm], Fx, Fy, Fz [N] and phase code.
    """

    status: str
    success: bool
    seconds: float
    steps: int
    peak_force: float
    safety_events: list[dict[str, Any]] = field(default_factory=list)
    safety_counts: dict[str, int] = field(default_factory=dict)
    final_pose: list[float] = field(default_factory=list)
    latency_s: list[float] = field(default_factory=list)
    trace: dict[str, list[float]] | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def run_strategy(
    robot: Any,
    strategy: Any,
    *,
    limits: SafetyLimits | None = None,
    time_limit_s: float = 15.0,
    max_steps: int | None = None,
    record: bool = False,
    on_cycle: Any = None,
) -> EpisodeResult:
    """Run ``strategy`` on ``robot`` until success, a time/step limit or a safety stop.

    Parameters
    ----------
    robot : Robot
        Wrapped here in :class:`SafeRobot` (every command and sample is checked).
    strategy : controller with ``reset()``, ``select_action(obs)``, ``cycle_s`` and
        ``history_samples``
    limits : SafetyLimits, optional
    time_limit_s : float, default 15
    max_steps : int, optional
        Cycles at most (default: as many as the time limit allows).
    record : bool, default False
        Keep a per-cycle trace (figures, GIF).
    on_cycle : callable, optional
        ``on_cycle(robot, obs)`` after each observation (e.g. to render frames).

    Returns
    -------
    EpisodeResult
    """
    if not time_limit_s > 0:
        raise ConfigError(f"time_limit_s must be > 0, got {time_limit_s!r}")
    safe = robot if isinstance(robot, SafeRobot) else SafeRobot(robot, limits)
    strategy.reset()
    cycle = float(strategy.cycle_s)
    hist = int(getattr(strategy, "history_samples", 0))
    # without an explicit step limit the time limit decides (steps * cycle ~ time)
    step_limited = max_steps is not None
    max_steps = int(max_steps) if step_limited else int(np.ceil(time_limit_s / cycle)) + 1
    t0 = safe.time()
    steps = 0
    status = "time_limit"
    latency: list[float] = []
    trace: dict[str, list[float]] | None = (
        {k: [] for k in ("t", "x", "y", "z", "fx", "fy", "fz", "phase")} if record else None
    )
    while True:
        obs = observe(safe, hist)
        if on_cycle is not None:
            on_cycle(robot, obs)
        if trace is not None:
            p, w = obs["pose"], obs["wrench"]
            values = (obs["time"] - t0, *p[:3], *w[:3])
            for k, v in zip(("t", "x", "y", "z", "fx", "fy", "fz"), values, strict=True):
                trace[k].append(float(v))
            trace["phase"].append(PHASE_CODES.get(getattr(strategy, "phase", ""), -1))
        if obs["time"] - t0 >= time_limit_s:
            status = "time_limit"
            break
        if steps >= max_steps:
            status = "step_limit" if step_limited else "time_limit"
            break
        try:
            t_start = _time.perf_counter()
            action = strategy.select_action(obs)
            if action.done:
                status = "blocked" if action.phase == "blocked" else "success"
                break
            safe.move_relative(action.move_mm)
            latency.append(_time.perf_counter() - t_start)
            safe.step(cycle)
        except SafetyError:
            status = "safety"
            break
        steps += 1
    return EpisodeResult(
        status=status,
        success=status == "success",
        seconds=float(safe.time() - t0),
        steps=steps,
        peak_force=float(safe.peak_force),
        safety_events=[e.to_dict() for e in safe.events],
        safety_counts=safe.counts(),
        final_pose=[float(v) for v in safe.pose()],
        latency_s=latency,
        trace=trace,
    )

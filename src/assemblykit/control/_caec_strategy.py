"""The CAEC servo (seed 002 §3.4, §4.4.3, Algorithm 1), the buckling attempts and their loop.

One phase machine, :class:`CaecAssembly`, in the controller style of
:mod:`assemblykit.control.strategies` (``reset()`` / ``select_action(obs)`` once per 8 ms
cycle of twin time):

``servo`` (Algorithm 1; only with a model)
    every cycle: the 18-channel observation (reference and current camera pair, reference
    and current tactile image), the model's causal ``predict_step(obs, state)`` gives the
    6-DoF deviation ``Δ`` (mm, deg; the state — the last prediction — is carried from cycle
    to cycle, seed 002 §3.3), and the command moves by :func:`servo_increment`: toward the
    current (measured) pose minus ``Δ`` (§3.4: "applied as incremental updates to the
    end-effector's current pose"; measured rather than commanded, since the twin's arm
    follows its impedance reference with a lag and an integrating servo wound up and
    diverged), clamped to 0.5 mm / 0.1 rad per cycle and to 10 mm/s / 1.5 rad/s (at 125 Hz
    the speed limits bind: 0.08 mm and 0.012 rad per cycle), with adaptive damping: the
    step limit falls linearly with the predicted deviation norm below ``damping_mm``
    (2.5 mm, the §4.2 range) / ``damping_deg`` (30°), down to ``min_damping`` of it. The
    rotation damping is wide because of the twin: a 0.57° tool rotation swings the face
    by up to 0.45 mm (impedance-controlled arm, ~2 Hz ringing). Measured with the true
    deviation as the prediction (quick scene, episodes 5-12): the integrating servo
    (command += -Δ) hit the safety layer in 6 of 6 episodes; toward measured - Δ at 1 mm /
    1° in 3 of 6; at 2.5 mm / 10° and 2.5 mm / 30° all 8 converged and mated at the first
    press (mean 71 and 49 cycles), also with 0.2 mm / 0.2° Gaussian noise added to the
    prediction every cycle. The servo stops when ``|Δ_pos| < 0.5 mm``
    and ``|Δ_rot| < 0.3°`` (our reading of §4.4.3's "0.3 rad": 0.3 rad = 17° exceeds the
    whole ±3° disturbance range, so taken literally the rotation test could never fail;
    §4.3 sets the success thresholds at 1 mm and — from Table 1, whose 0.33° mean rotation
    error is "34 % under the threshold" — 0.5°, and 0.3° sits under it as 0.5 mm sits
    under 1 mm), or after ``max_cycles`` cycles (``reservo_cycles`` for a re-servo). The
    last correction (Algorithm 1 updates ``α_t`` before it tests ``Δ``) is then made in
    full, walked at the speed limits.
``press`` (a buckling attempt)
    from the servo's end pose: shift to the next point of seed 003's buckling spiral
    (:func:`~assemblykit.control._mpcc_strategy.buckling_points`: the centre first, then
    0.1 mm rings; the CAEC paper names no search, and a re-servo from the same pose would
    often repeat the same guess), descend ``approach_mm`` at ``approach_speed_mm_s``, then
    press at ``press_speed_mm_s`` with the force held under ``block_force_n``; reaching
    ``mate_drop_mm`` below the servo's end pose is a mate (success), no depth gained for
    ``stall_s`` at ``Fz >= block_force_n / 2`` is *blocked*: one failed buckling iteration.
    Lift back to the servo's end height and re-servo (the model sees the new observation;
    without a model, the next spiral point), at most ``max_attempts`` presses.

The loop :func:`run_caec_strategy` is :func:`assemblykit.control._loop.run_strategy` with
the observation rendered only in cycles whose strategy ``wants_observation`` and 6-DoF moves
through :class:`~assemblykit.control._caec_robot.PoseSafeRobot`.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from assemblykit.control._caec_robot import CYCLE_S, PoseSafeRobot, PoseSafetyLimits
from assemblykit.control._loop import observe
from assemblykit.control._mpcc_strategy import buckling_points
from assemblykit.control._press import ForceLimitedPress
from assemblykit.control.strategies import Action
from assemblykit.errors import ConfigError, SafetyError
from assemblykit.registry import STRATEGIES

__all__ = [
    "CaecAction",
    "CaecAssembly",
    "CaecEpisode",
    "converged",
    "run_caec_strategy",
    "servo_increment",
    "tracking_lag",
]


@dataclass
class CaecAction(Action):
    """An :class:`~assemblykit.control.strategies.Action` plus a rotation increment [rad]."""

    rot_rad: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @property
    def move6(self) -> np.ndarray:
        return np.concatenate([np.asarray(self.move_mm, float), np.asarray(self.rot_rad, float)])


def servo_increment(
    deviation: Any,
    *,
    lag: Any = None,
    cycle_s: float = CYCLE_S,
    gain: float = 1.0,
    max_step_mm: float = 0.5,
    max_rot_step_rad: float = 0.1,
    max_speed_mm_s: float = 10.0,
    max_rot_speed_rad_s: float = 1.5,
    damping_mm: float = 2.5,
    damping_deg: float = 30.0,
    min_damping: float = 0.1,
) -> np.ndarray:
    """One cycle's correction ``(dx, dy, dz [mm], drx, dry, drz [rad])`` for a deviation.

    ``deviation`` is the predicted ``(Δx, Δy, Δz [mm], Δrx, Δry, Δrz [deg])`` of the current
    (measured) pose; ``lag`` the measured pose minus the commanded one (mm, rad: the arm's
    tracking lag under its impedance, zero for a stiff arm). The correction moves the
    *command* toward ``measured - gain · Δ`` — the update of the current pose that seed 002
    §3.4 names, which does not wind up while the arm lags its command — with its translation
    and rotation parts each shortened to ``limit · clip(|Δ| / damping, min_damping, 1)``,
    ``limit`` the tighter of the per-cycle increment and the speed limit times ``cycle_s``.
    NaN in, NaN out (the safety layer stops it).
    """
    d = np.asarray(deviation, dtype=float).reshape(6)
    off = np.zeros(6) if lag is None else np.asarray(lag, dtype=float).reshape(6)
    out = np.empty(6)
    parts = (
        (slice(0, 3), d[:3], min(max_step_mm, max_speed_mm_s * cycle_s), damping_mm),
        (
            slice(3, 6),
            np.radians(d[3:]),
            min(max_rot_step_rad, max_rot_speed_rad_s * cycle_s),
            math.radians(damping_deg),
        ),  # fmt: skip
    )
    for sl, dev, limit, damp in parts:
        u = off[sl] - gain * dev
        norm = float(np.linalg.norm(dev))
        if not np.isfinite(u).all():
            out[sl] = u
            continue
        cap = limit * min(1.0, max(min_damping, norm / damp))
        length = float(np.linalg.norm(u))
        out[sl] = u if length <= cap else u * (cap / length)
    return out


def tracking_lag(obs: dict[str, Any]) -> np.ndarray:
    """Measured minus commanded pose (6,) [mm, rad] from an observation with ``target``
    and ``target_rot`` (zeros without them); the rotation in the commanded frame."""
    from scipy.spatial.transform import Rotation

    lag = np.zeros(6)
    if obs.get("target") is not None and obs.get("target_rot") is not None:
        lag[:3] = np.asarray(obs["pose"][:3], float) - np.asarray(obs["target"][:3], float)
        r_cmd = Rotation.from_rotvec(np.asarray(obs["target_rot"], float))
        lag[3:] = (
            r_cmd.inv() * Rotation.from_rotvec(np.asarray(obs["pose"][3:6], float))
        ).as_rotvec()
    return lag


def converged(deviation: Any, position_mm: float = 0.5, rotation_deg: float = 0.3) -> bool:
    """Algorithm 1's stop test: ``|Δ_pos| < position_mm`` and ``|Δ_rot| < rotation_deg``."""
    d = np.asarray(deviation, dtype=float).reshape(6)
    return bool(np.linalg.norm(d[:3]) < position_mm and np.linalg.norm(d[3:]) < rotation_deg)


def _positive(owner: str, **values: Any) -> None:
    for name, v in values.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (v > 0 and math.isfinite(v)):  # fmt: skip
            raise ConfigError(f"{owner}: {name} must be a finite number > 0, got {v!r}")


class CaecAssembly:
    """Servo (optional), then buckling attempts with re-servo (module docstring).

    Parameters
    ----------
    model : fitted estimator with ``predict_step(obs, state) -> (Δ (6,), state)`` or None
        ``Δ`` in mm and degrees, ``obs`` the (18, H, W) observation; None = calibration-only.
    cycle_s : float, default 0.008
    gain, max_step_mm, max_rot_step_rad, max_speed_mm_s, max_rot_speed_rad_s,
    damping_mm, damping_deg, min_damping : see :func:`servo_increment`
    stop_position_mm, stop_rotation_deg : float, default 0.5, 0.3
        Algorithm 1's thresholds (see the module docstring on the rotation unit).
    max_cycles : int, default 250
        Servo cycles at most before the first press (2 s at 125 Hz). Seed 002 §4.3's
        "15 iterations" count regression refinements in Fig. 9, not 8 ms cycles: at 10 mm/s
        a 2.5 mm error alone takes 31 cycles.
    reservo_cycles : int, default 125
        Servo cycles at most after a blocked press.
    approach_mm : float, default 3
        Free-air distance from the servo's end pose down to the first contact (the
        scene's hover height); the last ``slow_mm`` of it run at the press speed.
    mate_drop_mm : float, default 8
        Descent from the servo's end pose that counts as mated.
    approach_speed_mm_s, press_speed_mm_s, lift_speed_mm_s : float, default 8, 2, 8
    slow_mm : float, default 0.5
    block_force_n : float, default 10
    stall_s : float, default 0.3
    spiral_step_mm : float, default 0.1
    max_attempts : int, default 10
    """

    history_samples = 0

    def __init__(
        self,
        model: Any = None,
        *,
        cycle_s: float = CYCLE_S,
        gain: float = 1.0,
        max_step_mm: float = 0.5,
        max_rot_step_rad: float = 0.1,
        max_speed_mm_s: float = 10.0,
        max_rot_speed_rad_s: float = 1.5,
        damping_mm: float = 2.5,
        damping_deg: float = 30.0,
        min_damping: float = 0.1,
        stop_position_mm: float = 0.5,
        stop_rotation_deg: float = 0.3,
        max_cycles: int = 250,
        reservo_cycles: int = 125,
        approach_mm: float = 3.0,
        mate_drop_mm: float = 8.0,
        approach_speed_mm_s: float = 8.0,
        press_speed_mm_s: float = 2.0,
        lift_speed_mm_s: float = 8.0,
        slow_mm: float = 0.5,
        block_force_n: float = 10.0,
        stall_s: float = 0.3,
        spiral_step_mm: float = 0.1,
        max_attempts: int = 10,
    ):
        name = type(self).__name__
        _positive(
            name, cycle_s=cycle_s, gain=gain, max_step_mm=max_step_mm,
            max_rot_step_rad=max_rot_step_rad, max_speed_mm_s=max_speed_mm_s,
            max_rot_speed_rad_s=max_rot_speed_rad_s, damping_mm=damping_mm,
            damping_deg=damping_deg, min_damping=min_damping, stop_position_mm=stop_position_mm,
            stop_rotation_deg=stop_rotation_deg, approach_mm=approach_mm,
            mate_drop_mm=mate_drop_mm, approach_speed_mm_s=approach_speed_mm_s,
            press_speed_mm_s=press_speed_mm_s, lift_speed_mm_s=lift_speed_mm_s,
            slow_mm=slow_mm, block_force_n=block_force_n, stall_s=stall_s,
        )  # fmt: skip
        if not 0 < min_damping <= 1:
            raise ConfigError(f"{name}: min_damping must be in (0, 1], got {min_damping!r}")
        if isinstance(spiral_step_mm, bool) or not isinstance(spiral_step_mm, (int, float)) or not spiral_step_mm >= 0:  # fmt: skip
            raise ConfigError(f"{name}: spiral_step_mm must be a number >= 0, got {spiral_step_mm!r}")  # fmt: skip
        for k, v, lo in (("max_cycles", max_cycles, 0), ("reservo_cycles", reservo_cycles, 0), ("max_attempts", max_attempts, 1)):  # fmt: skip
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ConfigError(f"{name}: {k} must be an int >= {lo}, got {v!r}")
        if model is not None and not callable(getattr(model, "predict_step", None)):
            raise ConfigError(f"{name}: model must have predict_step(obs, state)")
        self.model = model
        self.cycle_s = float(cycle_s)
        self.servo_params = {
            "cycle_s": self.cycle_s, "gain": float(gain), "max_step_mm": float(max_step_mm),
            "max_rot_step_rad": float(max_rot_step_rad), "max_speed_mm_s": float(max_speed_mm_s),
            "max_rot_speed_rad_s": float(max_rot_speed_rad_s), "damping_mm": float(damping_mm),
            "damping_deg": float(damping_deg), "min_damping": float(min_damping),
        }  # fmt: skip
        self.stop_position_mm = float(stop_position_mm)
        self.stop_rotation_deg = float(stop_rotation_deg)
        self.max_cycles = int(max_cycles)
        self.reservo_cycles = int(reservo_cycles)
        self.approach_mm = float(approach_mm)
        self.mate_drop_mm = float(mate_drop_mm)
        self.approach_speed_mm_s = float(approach_speed_mm_s)
        self.press_speed_mm_s = float(press_speed_mm_s)
        self.lift_speed_mm_s = float(lift_speed_mm_s)
        self.slow_mm = min(float(slow_mm), self.approach_mm)
        self.block_force_n = float(block_force_n)
        self.stall_s = float(stall_s)
        self.spiral_step_mm = float(spiral_step_mm)
        self.max_attempts = int(max_attempts)
        self.reset()

    # ---- state ------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the previous trial."""
        self.phase = "servo" if self.model is not None else "press"
        self.stage = "shift"
        self.attempts = 0  # buckling iterations (presses) started
        self.descents = 0  # approaches begun (the runner reads the deviation then)
        self.servo_cycles = 0  # servo cycles over the trial
        self.servo_runs: list[dict[str, Any]] = []  # per servo: cycles, converged
        self.predictions: list[list[float]] = []  # Δ (mm, deg) per servo cycle
        self.mated = False
        self.succeeded = False
        self.failure = ""
        self.points = buckling_points(self.max_attempts, self.spiral_step_mm)
        self._state: Any = None
        self._n = 0  # cycles of the current servo
        self._z0: float | None = None  # servo end height (believed frame)
        self._centre: np.ndarray | None = None
        self._pending = np.zeros(6)
        # the catch moves at most what the pose limits allow per cycle
        catch = min(
            self.servo_params["max_step_mm"], self.servo_params["max_speed_mm_s"] * self.cycle_s
        )
        self._presser = ForceLimitedPress(
            speed_mm_s=self.press_speed_mm_s, block_force_n=self.block_force_n,
            stall_s=self.stall_s, cycle_s=self.cycle_s, backoff_mm_per_n=0.01,
            max_catch_mm=catch,
        )  # fmt: skip
        self._lifter = ForceLimitedPress(
            speed_mm_s=self.lift_speed_mm_s, block_force_n=self.block_force_n,
            stall_s=self.stall_s, cycle_s=self.cycle_s, backoff_mm_per_n=0.01,
            max_catch_mm=catch, direction=1,
        )  # fmt: skip

    @property
    def wants_observation(self) -> bool:
        """The next cycle needs the 18-channel observation (the runner renders only then)."""
        return self.phase == "servo"

    def _finish(self, success: bool, failure: str = "") -> CaecAction:
        self.phase, self.succeeded, self.failure = "done", success, failure
        return CaecAction(np.zeros(3), done=True, phase="done")

    # ---- the controller -----------------------------------------------------------------
    def select_action(self, obs: dict[str, Any]) -> CaecAction:
        """This cycle's command (see the module docstring)."""
        if self.phase == "servo":
            action = self._servo(obs)
            if action is not None:
                return action
        if self.phase == "press":
            return self._press(obs)
        return self._finish(self.succeeded, self.failure)

    def _servo(self, obs: dict[str, Any]) -> CaecAction | None:
        if obs.get("observation") is None:  # the runner renders in the next cycle
            return CaecAction(np.zeros(3), phase="servo")
        pred, self._state = self.model.predict_step(obs["observation"], self._state)
        pred = np.asarray(pred, dtype=float).reshape(6)
        self.predictions.append(pred.tolist())
        limit = self.max_cycles if self.attempts == 0 else self.reservo_cycles
        done = converged(pred, self.stop_position_mm, self.stop_rotation_deg)
        if np.isfinite(pred).all() and (done or self._n >= limit):
            # Algorithm 1 line 6 before line 7: the last correction α_t = α_{t-1} + f(Δ) is
            # made, walked at the speed limits, then the press starts where it ends
            self.servo_runs.append({"cycles": self._n, "converged": done})
            target = np.asarray(obs.get("target", obs["pose"]), dtype=float)
            final = tracking_lag(obs) - self.servo_params["gain"] * np.concatenate([pred[:3], np.radians(pred[3:])])  # fmt: skip
            self._z0 = float(target[2] + final[2])
            self._centre = target[:2] + final[:2]
            self.phase, self.stage, self._n = "press", "shift", 0
            self._plan_shift(target, final)
            return None
        self._n += 1
        self.servo_cycles += 1
        u = servo_increment(pred, lag=tracking_lag(obs), **self.servo_params)
        return CaecAction(u[:3], phase="servo", rot_rad=u[3:])

    def _plan_shift(self, target: np.ndarray, final: np.ndarray | None = None) -> None:
        """Pending move to this attempt's buckling point (plus the servo's last correction)."""
        goal = self._centre + self.points[min(self.attempts, len(self.points) - 1)]
        self._pending = np.zeros(6) if final is None else final.copy()
        self._pending[:2] = goal - target[:2]
        self._pending[2] = self._z0 - target[2]

    def _walk(self) -> CaecAction | None:
        """One cycle of the pending move at the speed limits (None when it is done)."""
        p = self.servo_params
        c = self.cycle_s
        vp = min(self.approach_speed_mm_s, p["max_speed_mm_s"], p["max_step_mm"] / c) * c
        vr = min(p["max_rot_speed_rad_s"], p["max_rot_step_rad"] / c) * c
        step = self._pending.copy()
        lp, lr = float(np.linalg.norm(step[:3])), float(np.linalg.norm(step[3:]))
        if lp <= 1e-9 and lr <= 1e-12:
            return None
        if lp > vp:
            step[:3] *= vp / lp
        if lr > vr:
            step[3:] *= vr / lr
        self._pending = self._pending - step
        return CaecAction(step[:3], phase="press", rot_rad=step[3:])

    def _press(self, obs: dict[str, Any]) -> CaecAction:
        z = float(obs["pose"][2])
        target = np.asarray(obs.get("target", obs["pose"]), dtype=float)
        cz = float(target[2])
        fz = float(obs["wrench"][2])
        c = self.cycle_s
        if self._z0 is None:  # calibration-only: the start pose is the centre
            self._z0, self._centre = cz, target[:2].copy()
            self._plan_shift(target)
        if self.stage == "shift":
            action = self._walk()
            if action is not None:
                return action
            self.stage = "descend"
            self.descents += 1
        if self.stage == "descend":
            floor = self._z0 - (self.approach_mm - self.slow_mm)
            if cz > floor + 1e-9:
                dz = max(-self.approach_speed_mm_s * c, floor - cz)
                return CaecAction(np.array([0.0, 0.0, dz]), phase="press")
            self.stage = "press"
            self.attempts += 1
            self._presser.start(z)
        if self.stage == "press":
            if z <= self._z0 - self.mate_drop_mm:
                self.mated = self.succeeded = True
                return self._finish(True)
            dz = self._presser.step(z, cz, fz)  # force-limited, with the slip catch
            if dz is not None:
                return CaecAction(np.array([0.0, 0.0, dz]), phase="press")
            if self.attempts >= self.max_attempts:
                return self._finish(False, "blocked")
            self.stage = "lift"
            self._lifter.start(z)
        if self.stage == "lift":
            if cz < self._z0 - 1e-9:  # force-limited and slip-caught (a stuck pin pulls)
                dz = self._lifter.step(z, cz, -fz)
                dz = min(dz, self._z0 - cz) if dz > 0 else dz
                return CaecAction(np.array([0.0, 0.0, dz]), phase="press")
            if z < self._z0 - self.approach_mm / 2:  # the pins must be out first
                return CaecAction(np.zeros(3), phase="press")
            if self.model is not None:
                self.phase, self._n = "servo", 0
                return CaecAction(np.zeros(3), phase="servo")
            self.stage = "shift"
            self._plan_shift(target)
            return CaecAction(np.zeros(3), phase="press")
        return CaecAction(np.zeros(3), phase="press")


# ---- the loop ---------------------------------------------------------------------------


@dataclass
class CaecEpisode:
    """One run of a CAEC strategy on one start state.

    ``status``: ``"success"``, ``"blocked"``, ``"time_limit"``, ``"safety"`` or
    ``"false_mate"`` (the press reached the mate depth but the twin's ``mated()`` says no,
    e.g. the part slipped in the grasp);
    ``attempts``: buckling iterations (presses); deviations are the true TCP deviation
    (dx, dy, dz [mm], rx, ry, rz [deg]) at the start, when the first approach starts
    (``aligned_deviation``: after the servo and its last correction, before the descent)
    and when the last one starts (``final_deviation``);
    ``alignment`` holds per servo cycle the prediction and the true deviation;
    ``latency_s`` per servo cycle the wall time from the observation (rendering included)
    to the command.
    """

    status: str
    success: bool
    mated: bool
    attempts: int
    servo_cycles: int
    servo_runs: list[dict[str, Any]]
    seconds: float
    steps: int
    peak_force: float
    start_deviation: list[float]
    aligned_deviation: list[float] | None
    final_deviation: list[float] | None
    alignment: list[dict[str, Any]] = field(default_factory=list)
    safety_events: list[dict[str, Any]] = field(default_factory=list)
    safety_counts: dict[str, int] = field(default_factory=dict)
    latency_s: list[float] = field(default_factory=list)
    recording: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def run_caec_strategy(
    robot: Any,
    strategy: CaecAssembly,
    *,
    limits: PoseSafetyLimits | None = None,
    time_limit_s: float = 20.0,
    record: bool = False,
) -> CaecEpisode:
    """Run ``strategy`` on a 6-DoF robot through :class:`PoseSafeRobot`.

    The robot needs ``observation()`` (the (18, H, W) model input) when the strategy has a
    model, and ``true_deviation()`` (reports only). ``record=True`` also renders the
    observation in press cycles and keeps, per cycle, the observation, the contact force
    (the robot's ``contact_force()`` where it has one, else ``|F|`` of the wrench) and the
    phase (the gate figure), plus the raw and filtered taxels of the cycle with the
    largest contact force (the tactile figure) when the robot has ``taxel_frames()``.
    """
    if not time_limit_s > 0:
        raise ConfigError(f"time_limit_s must be > 0, got {time_limit_s!r}")
    safe = PoseSafeRobot(robot, limits)
    strategy.reset()
    t0 = safe.time()
    status, steps = "time_limit", 0
    latency: list[float] = []
    alignment: list[dict[str, Any]] = []
    aligned: list[float] | None = None
    last_press: list[float] | None = None
    presses = 0
    rec: dict[str, Any] | None = {"obs": [], "force": [], "phase": [], "t": []} if record else None
    best_f, taxels = -1.0, None
    start = [float(v) for v in robot.true_deviation()]
    while True:
        obs = observe(safe)
        obs["target"] = safe.target
        obs["target_rot"] = safe.rotation_target
        want = strategy.wants_observation
        t_render = _time.perf_counter()
        if want or record:
            obs["observation"] = robot.observation()
        render_s = _time.perf_counter() - t_render if want else 0.0
        if rec is not None:
            truth = getattr(robot, "contact_force", None)  # the twin's, for the figure
            f = float(np.linalg.norm(truth() if callable(truth) else obs["wrench"][:3]))
            rec["obs"].append(obs["observation"])
            rec["force"].append(f)
            rec["phase"].append(strategy.phase)
            rec["t"].append(obs["time"] - t0)
            if f > best_f and hasattr(robot, "taxel_frames"):
                best_f, taxels = f, robot.taxel_frames()
        if not want:
            obs["observation"] = None
        if obs["time"] - t0 >= time_limit_s:
            break
        try:
            t_start = _time.perf_counter()
            n_pred = len(strategy.predictions)
            action = strategy.select_action(obs)
            if len(strategy.predictions) > n_pred:
                true = [float(v) for v in robot.true_deviation()]
                alignment.append({"predicted": strategy.predictions[-1], "true": true})
            if strategy.descents > presses:  # at the hover pose, before the descent
                presses = strategy.descents
                last_press = [float(v) for v in robot.true_deviation()]
                if aligned is None:
                    aligned = last_press
            if action.done:
                status = "success" if strategy.succeeded else (strategy.failure or "failed")
                if (
                    status == "success"
                    and callable(getattr(robot, "mated", None))
                    and not robot.mated()
                ):
                    status = "false_mate"  # the depth was reached, the twin says not mated
                break
            safe.move_pose_relative(action.move6)
            if len(strategy.predictions) > n_pred:  # a servo cycle: observe to command
                latency.append(_time.perf_counter() - t_start + render_s)
            safe.step(strategy.cycle_s)
        except SafetyError:
            status = "safety"
            break
        steps += 1
    if rec is not None and taxels is not None:
        rec["taxels_raw"], rec["taxels_filtered"] = taxels
    return CaecEpisode(
        status=status,
        success=status == "success",
        mated=bool(strategy.mated),
        attempts=int(strategy.attempts),
        servo_cycles=int(strategy.servo_cycles),
        servo_runs=list(strategy.servo_runs),
        seconds=float(safe.time() - t0),
        steps=steps,
        peak_force=float(safe.peak_force),
        start_deviation=start,
        aligned_deviation=aligned,
        final_deviation=last_press,
        alignment=alignment,
        safety_events=[e.to_dict() for e in safe.events],
        safety_counts=safe.counts(),
        latency_s=latency,
        recording=rec,
    )


# ---- registry ---------------------------------------------------------------------------


@STRATEGIES.register("caec-servo", learned=True, scene="caec", seed="002")
def caec_servo(**params: Any) -> CaecAssembly:
    """Seed 002: 125 Hz 6-DoF servo on the model's predictions (Algorithm 1), buckling
    attempts with re-servo (needs ``model=``)."""
    if params.get("model") is None:
        raise ConfigError("caec-servo needs model= (a fitted estimator with predict_step)")
    return CaecAssembly(**params)


@STRATEGIES.register("caec-calibration-only", learned=False, scene="caec", seed="002")
def caec_calibration_only(**params: Any) -> CaecAssembly:
    """Baseline without vision or touch: the calibrated placement pressed as it is, the
    buckling spiral on blocked presses."""
    params.pop("model", None)
    return CaecAssembly(None, **params)

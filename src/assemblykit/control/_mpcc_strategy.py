"""MPCC assembly strategies (seed 003 §3.3, §4.3.4) and their control loop.

One phase machine, :class:`MpccAssembly`, in the controller style of
:mod:`assemblykit.control.strategies` (``reset()`` / ``select_action(obs)`` once per 20 ms
cycle, relative moves that the runner passes through the safety layer):

``align`` (seed 003 Algorithm 1; only with an aligner)
    image the pair, predict ``(Δx, Δy)`` with the DSNN (targets unscaled with the dataset's
    ``target_scale``: the deviation of the current pose from the aligned one, mm); stop when
    ``|Δx| <= Dx`` and ``|Δy| <= Dy`` (0.8 mm) or after ``T`` (7) moves, else move to
    ``α_t = α_{t-1} + f(Δx, Δy)`` and image again. ``f`` is the constant matrix that maps the
    network's output to robot motion; the DSNN here already regresses robot-frame mm, so
    ``f(Δ) = -gain · Δ`` (``gain`` = 1). Moves run in free air at the hover height, split
    into steps below the safety layer's step limit, and the arm rests ``settle_s`` before
    each image. With the LSTM head the hidden state is carried from one image to the next
    (``carry_state``), so step ``t`` sees steps ``<= t`` as in seed 003 §3.2.3.
``buckle`` (seed 003 §4.3.4: the buckling servo)
    the search is centred on the *predicted point*: the pose the last prediction names
    (``α_t + f(Δ)``, the correction Algorithm 1 leaves unapplied when it stops inside the
    tolerance), or the start pose without an aligner (calibration-only, the RT18 row of
    Table 3). Each buckling attempt descends fast to ``slow_height_mm`` above the pin tips,
    rests ``settle_s``, then presses at ``press_speed_mm_s`` with the force held under ``block_force_n``; no
    depth gained for ``stall_s`` means blocked (the pins on the female's face, or stuck in
    the holes): lift to ``lift_height_mm`` above the tips (slowly while the pins may be in
    the holes), shift to the next point of the circular spiral around the centre — 0.1 mm
    rings in the 8 directions up, left, down, right, upper left, lower left, lower right,
    upper right — and press again.
    Reaching ``mate_depth_mm`` means mated; ``max_attempts`` blocked presses end the trial
    as a failure.
``fasten`` (seed 003 §3.3: "the empirical angles obtained from the host computer's
teaching")
    turn the coupling ring to the taught angle at ``ring_speed_deg_s``; done when the ring is
    within ``ring_tolerance_deg`` of it.

The loop :func:`run_mpcc_strategy` is :func:`assemblykit.control._loop.run_strategy` plus
the two doors that loop has no use for: the camera pair (``obs["images"]``,
``obs["reference"]``, rendered only in cycles whose strategy ``wants_images``) and the
ring (``Action.ring_rad`` -> ``robot.turn_ring``); moves and every sensor sample go
through :class:`~assemblykit.control.safety.SafeRobot`.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from assemblykit.control._loop import observe
from assemblykit.control._press import ForceLimitedPress
from assemblykit.control.safety import SafeRobot, SafetyLimits
from assemblykit.control.strategies import Action
from assemblykit.errors import ConfigError, SafetyError
from assemblykit.registry import STRATEGIES

__all__ = [
    "SPIRAL_DIRECTIONS",
    "MpccAction",
    "MpccAssembly",
    "MpccEpisode",
    "buckling_points",
    "run_mpcc_strategy",
]

#: Seed 003 §4.3.4's order: up, left, down, right, upper left, lower left, lower right,
#: upper right (up = +y, right = +x of the robot frame), unit vectors.
SPIRAL_DIRECTIONS = tuple(
    (x / math.hypot(x, y), y / math.hypot(x, y))
    for x, y in ((0, 1), (-1, 0), (0, -1), (1, 0), (-1, 1), (-1, -1), (1, -1), (1, 1))
)


def buckling_points(n: int, step_mm: float = 0.1) -> np.ndarray:
    """The first ``n`` buckling points (n, 2) [mm] around the centre: the centre, then
    rings of radius ``k * step_mm`` (k = 1, 2, ...) in :data:`SPIRAL_DIRECTIONS` order."""
    pts = [(0.0, 0.0)]
    k = 1
    while len(pts) < n:
        pts += [(k * step_mm * dx, k * step_mm * dy) for dx, dy in SPIRAL_DIRECTIONS]
        k += 1
    return np.asarray(pts[:n], dtype=float)


@dataclass
class MpccAction(Action):
    """An :class:`~assemblykit.control.strategies.Action` plus a coupling-ring target [rad]."""

    ring_rad: float | None = None


def _check(owner: str, **values: Any) -> None:
    for name, v in values.items():
        if (
            isinstance(v, bool)
            or not isinstance(v, (int, float))
            or not (v > 0 and math.isfinite(v))
        ):
            raise ConfigError(f"{owner}: {name} must be a finite number > 0, got {v!r}")


class MpccAssembly:
    """Align (optional), buckle with the spiral search, fasten the ring (module docstring).

    Parameters
    ----------
    aligner : DSNNRegressor or None
        Fitted Siamese aligner (``predict_step(ref, dev, state)``); None = calibration-only.
    max_offset_mm : float, default 2.6
        The dataset's ``meta["target_scale"]["max_offset_mm"]``: predictions ``t`` in [0, 1]
        are ``t * 2 max - max`` mm.
    tolerance_mm : float, default 0.8
        ``Dx = Dy`` (seed 003 §3.3).
    max_iterations : int, default 7
        ``T`` (seed 003 §3.3, §4.3.2).
    gain : float, default 1.0
        ``f(Δ) = -gain · Δ``.
    carry_state : bool, default False
        Carry the LSTM state between alignment images. Only for an aligner trained on
        alignment sequences: one trained on single samples (``assemblykit train``, whose mpcc
        "sequences" would be 20 unrelated offsets sharing a reference) repeats its first
        answer when the state is carried (measured on 200 trials: success at the first
        attempt 14.5-19.5 % carried, 79-82.5 % reset; seed 003 reports 83.1 %).
    move_speed_mm_s : float, default 25
        Free-air speed of alignment moves, lifts and shifts.
    settle_s : float, default 0.6
        Rest before each image: the arm under its Cartesian impedance rings with a ~0.5 s
        period after a move (0.07 mm overshoot after a 1.3 mm move); after 0.6 s it is
        within ~0.02 mm of the command.
    approach_speed_mm_s, press_speed_mm_s : float, default 10, 1
        Fast descent to ``slow_height_mm``, then the press (slow: pins that stick and slip
        in the holes release less stored force at a slow press; 2 mm/s gave force spikes
        above 40 N on the twin in 1 of 8 presses inside the capture range, 1 mm/s none).
    slow_height_mm : float, default 0.5
        Height above the (believed) pin tips where the press starts.
    block_force_n : float, default 8
        The press's force limit: above it the press backs off (a force-limited press).
    stall_s : float, default 0.6
        No depth gained for this long at ``Fz >= block_force_n / 2`` = blocked (a miss on
        the female's face, or pins stuck in the holes).
    slip_factor, max_catch_mm : float, default 1.5, 1.5
        The press's slip catch (:mod:`assemblykit.control._press`): a descent faster than
        ``slip_factor`` x the press speed re-anchors the command at the measured pose.
    mate_depth_mm : float, default 9.5
        Insertion depth that counts as mated (the pins are 10 mm; at 10 mm the female
        face meets the male's insulator).
    lift_height_mm : float, default 1.5
        Commanded height above the pin tips after a blocked press; the shift waits until
        the measured height is half of it (pins out of the holes).
    spiral_step_mm : float, default 0.1
        Ring spacing of the buckling spiral (seed 003 §4.3.4).
    max_attempts : int, default 10
        Buckling attempts (presses) at most.
    ring_angle_deg : float, default 90
        The taught fastening angle of the coupling ring.
    ring_speed_deg_s, ring_tolerance_deg : float, default 180, 3
    cycle_s : float, default 0.02
    """

    history_samples = 0

    def __init__(
        self,
        aligner: Any = None,
        *,
        max_offset_mm: float = 2.6,
        tolerance_mm: float = 0.8,
        max_iterations: int = 7,
        gain: float = 1.0,
        carry_state: bool = False,
        move_speed_mm_s: float = 25.0,
        settle_s: float = 0.6,
        approach_speed_mm_s: float = 10.0,
        press_speed_mm_s: float = 1.0,
        slow_height_mm: float = 0.5,
        block_force_n: float = 8.0,
        stall_s: float = 0.6,
        slip_factor: float = 1.5,
        max_catch_mm: float = 1.5,
        mate_depth_mm: float = 9.5,
        lift_height_mm: float = 1.5,
        spiral_step_mm: float = 0.1,
        max_attempts: int = 10,
        ring_angle_deg: float = 90.0,
        ring_speed_deg_s: float = 180.0,
        ring_tolerance_deg: float = 3.0,
        cycle_s: float = 0.02,
    ):
        name = type(self).__name__
        _check(
            name, max_offset_mm=max_offset_mm, tolerance_mm=tolerance_mm, gain=gain,
            move_speed_mm_s=move_speed_mm_s, settle_s=settle_s,
            approach_speed_mm_s=approach_speed_mm_s, press_speed_mm_s=press_speed_mm_s,
            slow_height_mm=slow_height_mm, block_force_n=block_force_n, stall_s=stall_s,
            slip_factor=slip_factor, max_catch_mm=max_catch_mm,
            mate_depth_mm=mate_depth_mm, lift_height_mm=lift_height_mm,
            spiral_step_mm=spiral_step_mm, ring_angle_deg=ring_angle_deg,
            ring_speed_deg_s=ring_speed_deg_s, ring_tolerance_deg=ring_tolerance_deg,
            cycle_s=cycle_s,
        )  # fmt: skip
        for k, v in (("max_iterations", max_iterations), ("max_attempts", max_attempts)):
            if (
                isinstance(v, bool)
                or not isinstance(v, int)
                or v < (0 if k == "max_iterations" else 1)
            ):
                raise ConfigError(f"{name}: {k} must be an int >= {0 if k == 'max_iterations' else 1}, got {v!r}")  # fmt: skip
        if aligner is not None and not hasattr(aligner, "predict_step"):
            raise ConfigError(f"{name}: aligner must have predict_step(ref, dev, state)")
        self.aligner = aligner
        self.max_offset_mm = float(max_offset_mm)
        self.tolerance_mm = float(tolerance_mm)
        self.max_iterations = int(max_iterations)
        self.gain = float(gain)
        self.carry_state = bool(carry_state)
        self.move_speed_mm_s = float(move_speed_mm_s)
        self.settle_s = float(settle_s)
        self.approach_speed_mm_s = float(approach_speed_mm_s)
        self.press_speed_mm_s = float(press_speed_mm_s)
        self.slow_height_mm = float(slow_height_mm)
        self.block_force_n = float(block_force_n)
        self.stall_s = float(stall_s)
        self.slip_factor = float(slip_factor)
        self.max_catch_mm = float(max_catch_mm)
        self.mate_depth_mm = float(mate_depth_mm)
        self.lift_height_mm = float(lift_height_mm)
        self.spiral_step_mm = float(spiral_step_mm)
        self.max_attempts = int(max_attempts)
        self.ring_angle_deg = float(ring_angle_deg)
        self.ring_speed_deg_s = float(ring_speed_deg_s)
        self.ring_tolerance_deg = float(ring_tolerance_deg)
        self.cycle_s = float(cycle_s)
        self.reset()

    # ---- state ------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the previous trial."""
        self.phase = "align" if self.aligner is not None else "buckle"
        self.stage = "image" if self.aligner is not None else "descend"
        self.iterations = 0  # alignment moves made (t of Algorithm 1)
        self.predictions: list[list[float]] = []  # Δ (mm) per image
        self.poses: list[list[float]] = []  # believed TCP x, y (mm) at each image
        self.attempts = 0
        self.mated = False
        self.succeeded = False
        self.failure = ""
        self.centre: np.ndarray | None = None
        self.points = buckling_points(self.max_attempts, self.spiral_step_mm)
        self._state: Any = None
        self._pending = np.zeros(3)
        self._wait = 0
        self._ring = 0.0
        self._presser = ForceLimitedPress(
            speed_mm_s=self.press_speed_mm_s, block_force_n=self.block_force_n,
            stall_s=self.stall_s, cycle_s=self.cycle_s, backoff_mm_per_n=1.0 / 16.0,
            slip_factor=self.slip_factor, max_catch_mm=self.max_catch_mm,
        )  # fmt: skip
        self._lifter = ForceLimitedPress(
            speed_mm_s=self.press_speed_mm_s, block_force_n=self.block_force_n,
            stall_s=self.stall_s, cycle_s=self.cycle_s, backoff_mm_per_n=1.0 / 16.0,
            slip_factor=self.slip_factor, max_catch_mm=self.max_catch_mm, direction=1,
        )  # fmt: skip

    @property
    def wants_images(self) -> bool:
        """The next cycle needs the camera pair (the runner renders only then)."""
        return self.phase == "align" and self.stage == "image" and self._wait <= 0

    # ---- helpers ------------------------------------------------------------------------
    def _predict(self, obs: dict[str, Any]) -> np.ndarray:
        ref, dev = obs["reference"], obs["images"]
        state = self._state if self.carry_state else None
        t, self._state = self.aligner.predict_step(ref, dev, state)
        t = np.asarray(t, dtype=float).reshape(-1)[:2]
        return t * (2.0 * self.max_offset_mm) - self.max_offset_mm

    def _walk(self, phase: str) -> MpccAction | None:
        """One cycle of the pending free-air move (None when it is done)."""
        v = self.move_speed_mm_s * self.cycle_s
        length = float(np.linalg.norm(self._pending))
        if not np.isfinite(length):  # a NaN prediction: the safety layer stops it
            move, self._pending = self._pending.copy(), np.zeros(3)
            return MpccAction(move, phase=phase)
        if length <= 1e-9:
            return None
        step = self._pending if length <= v else self._pending * (v / length)
        self._pending = self._pending - step
        return MpccAction(step.copy(), phase=phase)

    def _finish(self, success: bool, failure: str = "") -> MpccAction:
        self.phase, self.succeeded, self.failure = "done", success, failure
        return MpccAction(np.zeros(3), done=True, phase="done")

    # ---- the controller -----------------------------------------------------------------
    def select_action(self, obs: dict[str, Any]) -> MpccAction:
        """This cycle's command (see the module docstring)."""
        if self.phase == "align":
            action = self._align(obs)
            if action is not None:
                return action
        if self.phase == "buckle":
            action = self._buckle(obs)
            if action is not None:
                return action
        if self.phase == "fasten":
            return self._fasten(obs)
        return self._finish(self.succeeded, self.failure)

    def _align(self, obs: dict[str, Any]) -> MpccAction | None:
        if self.stage == "move":
            action = self._walk("align")
            if action is not None:
                return action
            self.stage, self._wait = "image", int(round(self.settle_s / self.cycle_s))
        if self._wait > 0:
            self._wait -= 1
            return MpccAction(np.zeros(3), phase="align")
        if obs.get("images") is None:  # the runner renders in the next cycle
            return MpccAction(np.zeros(3), phase="align")
        delta = self._predict(obs)
        self.predictions.append(delta.tolist())
        self.poses.append([float(v) for v in obs["pose"][:2]])
        step = -self.gain * delta  # f(Δ) of Algorithm 1 line 2
        inside = bool(np.all(np.abs(delta) <= self.tolerance_mm))
        if inside or self.iterations >= self.max_iterations or not np.isfinite(delta).all():
            # Ω is true: mate around the point the last prediction names
            here = np.asarray(obs.get("target", obs["pose"])[:2], dtype=float)
            self.centre = here + step
            self.phase, self.stage = "buckle", "shift"
            self._pending = np.array([step[0], step[1], 0.0])
            return None
        self.iterations += 1
        self._pending = np.array([step[0], step[1], 0.0])
        self.stage = "move"
        return self._walk("align") or MpccAction(np.zeros(3), phase="align")

    def _buckle(self, obs: dict[str, Any]) -> MpccAction | None:
        # heights of the free-air stages follow the *commanded* z (the impedance lags the
        # command by ~0.75 mm at 10 mm/s); contact decisions follow the measured pose
        z = float(obs["pose"][2])
        cz = float(obs.get("target", obs["pose"])[2])
        fz = float(obs["wrench"][2])
        c = self.cycle_s
        if self.centre is None:
            self.centre = np.asarray(obs["pose"][:2], dtype=float)
        if self.stage == "shift":
            action = self._walk("buckle")
            if action is not None:
                return action
            self.stage = "descend"
        if self.stage == "descend":
            if cz > self.slow_height_mm + 1e-9:
                dz = max(-self.approach_speed_mm_s * c, self.slow_height_mm - cz)
                return MpccAction(np.array([0.0, 0.0, dz]), phase="buckle")
            self.stage, self._wait = "hover", int(round(self.settle_s / self.cycle_s))
        if self.stage == "hover":  # come to rest above the tips: the press starts still
            if self._wait > 0:
                self._wait -= 1
                return MpccAction(np.zeros(3), phase="buckle")
            self.stage = "press"
            self.attempts += 1
            self._presser.start(z)
        if self.stage == "press":
            if z <= -self.mate_depth_mm:
                self.mated, self.phase = True, "fasten"
                return None
            # force-limited press with the slip catch (control._press); blocked = a miss on
            # the female's face or pins stuck in the holes
            dz = self._presser.step(z, cz, fz)
            if dz is None:
                if self.attempts >= self.max_attempts:
                    return self._finish(False, "blocked")
                target = self.centre + self.points[self.attempts]
                xy = np.asarray(obs.get("target", obs["pose"])[:2], dtype=float)
                self._pending = np.array([*(target - xy), 0.0])
                self.stage = "lift"
                self._lifter.start(z)
            else:
                return MpccAction(np.array([0.0, 0.0, dz]), phase="buckle")
        if self.stage == "lift":
            if z < 0.0:  # pins still in the holes (a stuck pin pulls): force-limited, slow
                dz = self._lifter.step(z, cz, -fz)
                dz = min(dz, max(0.0, self.lift_height_mm - cz)) if dz > 0 else dz
                return MpccAction(np.array([0.0, 0.0, dz]), phase="buckle")
            if cz < self.lift_height_mm - 1e-9:
                dz = min(self.move_speed_mm_s * c, self.lift_height_mm - cz)
                return MpccAction(np.array([0.0, 0.0, dz]), phase="buckle")
            if z < self.lift_height_mm / 2:  # the pins must be out before the shift
                return MpccAction(np.zeros(3), phase="buckle")
            self.stage = "shift"
            return self._walk("buckle") or MpccAction(np.zeros(3), phase="buckle")
        return None

    def _fasten(self, obs: dict[str, Any]) -> MpccAction:
        goal = math.radians(self.ring_angle_deg)
        angle = obs.get("ring_angle")
        if angle is not None and abs(float(angle) - goal) <= math.radians(self.ring_tolerance_deg):
            self.succeeded = True
            return self._finish(True)
        self._ring = min(goal, self._ring + math.radians(self.ring_speed_deg_s) * self.cycle_s)
        return MpccAction(np.zeros(3), phase="fasten", ring_rad=self._ring)


# ---- the loop ---------------------------------------------------------------------------


@dataclass
class MpccEpisode:
    """One run of an MPCC strategy on one start state.

    ``status``: ``"success"``, ``"blocked"`` (``max_attempts`` presses blocked),
    ``"time_limit"`` or ``"safety"``; ``attempts`` = buckling attempts (presses);
    ``alignment`` lists per alignment image the prediction and the true offset [mm].
    """

    status: str
    success: bool
    mated: bool
    attempts: int
    iterations: int
    seconds: float
    steps: int
    peak_force: float
    ring_angle_deg: float
    start_offset_mm: list[float]
    aligned_offset_mm: list[float] | None
    final_offset_mm: list[float]
    alignment: list[dict[str, Any]] = field(default_factory=list)
    safety_events: list[dict[str, Any]] = field(default_factory=list)
    safety_counts: dict[str, int] = field(default_factory=dict)
    latency_s: list[float] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def run_mpcc_strategy(
    robot: Any,
    strategy: MpccAssembly,
    *,
    limits: SafetyLimits | None = None,
    time_limit_s: float = 30.0,
) -> MpccEpisode:
    """Run ``strategy`` on an :class:`MpccTwinRobot` through the safety layer.

    ``aligned_offset_mm`` is the true offset when the first press starts (after the
    alignment, its final correction included): the error the mating starts with.
    """
    if not time_limit_s > 0:
        raise ConfigError(f"time_limit_s must be > 0, got {time_limit_s!r}")
    safe = SafeRobot(robot, limits)
    strategy.reset()
    t0 = safe.time()
    status, steps = "time_limit", 0
    latency: list[float] = []
    alignment: list[dict[str, Any]] = []
    aligned: list[float] | None = None
    true: list[float] | None = None
    while True:
        obs = observe(safe)
        obs["target"] = safe.target
        obs["reference"] = getattr(robot, "reference", None)
        obs["ring_angle"] = float(robot.ring_angle())
        if strategy.wants_images:
            obs["images"] = robot.images()
            true = robot.true_offset_mm()[:2].tolist()
        if obs["time"] - t0 >= time_limit_s:
            break
        try:
            t_start = _time.perf_counter()
            n_pred = len(strategy.predictions)
            action = strategy.select_action(obs)
            if len(strategy.predictions) > n_pred:
                alignment.append({"predicted_mm": strategy.predictions[-1], "true_mm": true})
            if aligned is None and strategy.attempts >= 1:
                aligned = robot.true_offset_mm()[:2].tolist()
            if action.done:
                status = "success" if strategy.succeeded else (strategy.failure or "failed")
                break
            if getattr(action, "ring_rad", None) is not None:
                robot.turn_ring(safe.check_finite(action.ring_rad, "ring angle").item())
            safe.move_relative(action.move_mm)
            latency.append(_time.perf_counter() - t_start)
            safe.step(strategy.cycle_s)
        except SafetyError:
            status = "safety"
            break
        steps += 1
    return MpccEpisode(
        status=status,
        success=status == "success",
        mated=bool(strategy.mated),
        attempts=int(strategy.attempts),
        iterations=int(strategy.iterations),
        seconds=float(safe.time() - t0),
        steps=steps,
        peak_force=float(safe.peak_force),
        ring_angle_deg=math.degrees(float(robot.ring_angle())),
        start_offset_mm=[float(v) for v in robot.start_offset_mm[:2]],
        aligned_offset_mm=aligned,
        final_offset_mm=[float(v) for v in robot.true_offset_mm()],
        alignment=alignment,
        safety_events=[e.to_dict() for e in safe.events],
        safety_counts=safe.counts(),
        latency_s=latency,
    )


# ---- registry ---------------------------------------------------------------------------


@STRATEGIES.register("iterative-alignment", learned=True, scene="mpcc", seed="003")
def iterative_alignment(**params: Any) -> MpccAssembly:
    """Seed 003: DSNN iterative alignment (Algorithm 1), spiral buckling, ring turn
    (needs ``aligner=``)."""
    if params.get("aligner") is None:
        raise ConfigError("iterative-alignment needs aligner= (a fitted DSNNRegressor)")
    return MpccAssembly(**params)


@STRATEGIES.register("calibration-only", learned=False, scene="mpcc", seed="003")
def calibration_only(**params: Any) -> MpccAssembly:
    """Seed 003 Table 3 row RT18: the calibrated placement, straight to the buckling search."""
    params.pop("aligner", None)
    return MpccAssembly(None, **params)

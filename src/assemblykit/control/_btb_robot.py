"""The BtB connector twin behind the Robot protocol, and the BtB strategies on it.

:class:`BtbTwinRobot` is :class:`assemblykit.sim.btb.BtbTwin` (the collection's scene and
randomisation, stepped one 1 kHz sensor sample at a time) as a
:class:`~assemblykit.control.robot.Robot`, so the seed-000 mating loop runs through
:func:`~assemblykit.control._loop.run_strategy`, the safety layer and the fault injector
like the peg strategies:

- channels ``Fx Fy Fz Mx My Mz`` (tared DynPick readings, tared on the collection's
  ``tare_s`` at rest before the first cycle) at the sensor rate;
- ``pose()`` in the nominal task frame: x, y the commanded XY moves from the start (the
  robot believes it starts at G; the true offset is :meth:`BtbTwinRobot.true_offset_mm`),
  z the plug bottom above the receptacle's wall top [mm] from the EE joint (``approach_mm``
  at the start, ``-0.5`` seated);
- ``move_relative`` drives z as a linear ramp over ``motion_s`` (one sensor period); a
  sideways move is the XY stage moving the plug in the air, so it is refused while the
  plug is below the wall top;
- ``protective_stop()`` drops the motion in flight and holds the EE where it is.

Strategies (registered in :data:`~assemblykit.registry.STRATEGIES`, ``scene="btb"``):

- ``btb-mating`` (learned, seed 000 §4.6.2): probe push, classify its 50-sample tared Fz
  series, then try the correcting offsets of the predicted region
  (:func:`btb_candidates`) until a push mates or ``max_pushes`` is reached; every push is
  classified (a non-finite output is a NaN move: the safety layer stops);
- ``btb-blind``: one push at the start position.

A push is the collection's: descend at ``speed_mm_s`` and hold at the target force or one
sensor period before the force limit (:func:`~assemblykit.sim.btb.btb_stop_rule`, read
through the safety layer and the fault injector), keep reading until the nominal push
duration, and judge mating from the EE height (plug on the seat within 0.01 mm). A
following-error gate holds the next descent step until the last one has been executed,
so a late command stream cannot add force unseen after the target is read. Between
pushes the plug retracts to the start height at ``retract_speed_mm_s`` and moves sideways.
A strategy that gives up retracts and holds until the run's time limit.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from assemblykit.control.robot import history_window
from assemblykit.errors import ConfigError
from assemblykit.registry import STRATEGIES

__all__ = [
    "BTB_CHANNELS",
    "BTB_REGION_RADIUS",
    "BtbBlind",
    "BtbMating",
    "BtbTwinRobot",
    "btb_candidates",
    "btb_safety_limits",
]

BTB_CHANNELS = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")

#: Normalised elliptic radius standing for each region class (the middle of its ring; seed
#: 000's classes are rings by distance from G, so they give the size of the correction,
#: not its direction); "outside" is the collection's 1.5x half-tolerance.
BTB_REGION_RADIUS = {
    "class1": 0.22,
    "class2": 0.575,
    "class3": 0.825,
    "class4": 1.1,
    "outside": 1.5,
}
_DIRECTIONS = ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1))


def btb_candidates(origin_mm: Any, label: str, config: Any) -> list[np.ndarray]:
    """The correcting offsets to try after a probe at ``origin_mm`` classed ``label``:
    ring radius x half-tolerance per axis, axes first, then diagonals (the direction is
    not observable from Fz alone)."""
    hx, hy = config.tolerance_x_mm / 2, config.tolerance_y_mm / 2
    r = BTB_REGION_RADIUS.get(label, 1.5)
    o = np.asarray(origin_mm, dtype=float)[:2]
    return [
        o - np.array([ux * r * hx, uy * r * hy]) / (np.sqrt(2) if ux and uy else 1.0)
        for ux, uy in _DIRECTIONS
    ]


def btb_safety_limits(max_force_n: float = 40.0) -> Any:
    """The safety limits of the BtB cell.

    Steps up to 0.5 mm (the largest correction between candidates is 0.35 mm), a workspace
    of ±0.5 mm around the nominal position and 1 mm below to 4 mm above the wall top (the
    3 mm retraction included).

    The force limits are set by the cell's loading rate: a plug on the seat or a wall
    loads at the arm stiffness, 1000 N/mm x 5 mm/s = 5-6 N per 1 ms sample, and a push
    that stops at its 30 N target reads up to ~36 N (the sample it stops on, then held):

    - the F/T stop checks ``|F|`` alone, 1.5 N under the limit (``force_predict_samples
      = 0``): the one-sample look-ahead would stop every push that reads 33.5-36 N at its
      target (a rise of 5-6 N), and no look-ahead separates that push from one that goes
      on; a late command stream is the strategy's following-error gate's job
      (:class:`BtbMating`);
    - the sensor cross-check acts on two samples over 3 N (``max_force_mismatch_n = 3``,
      ``mismatch_samples = 2``; a single-sample spike passes): at 5 N per sample the
      default 10 samples would let a zeroed or frozen F/T sensor hide 50 N, and the
      monitor's own stop (no look-ahead) comes a sample too late. The strategy's
      following-error gate holds the descent on the first of the two samples (the arm's
      spring force no longer matches the reading). In the no-fault run both channels are
      the same reading.
    """
    from assemblykit.control.safety import SafetyLimits

    return SafetyLimits(
        max_force_n=max_force_n,
        max_step_mm=0.5,
        workspace_mm=((-0.5, 0.5), (-0.5, 0.5), (-1.0, 4.0)),
        force_predict_samples=0,
        max_force_mismatch_n=3.0,
        mismatch_samples=2,
    )


class BtbTwinRobot:
    """The BtB connector twin as a :class:`~assemblykit.control.robot.Robot`.

    Parameters
    ----------
    config : BtbConfig
    rng : numpy.random.Generator
        The trial's randomisation (friction, stiffness, sensor errors), drawn as
        :func:`~assemblykit.sim.btb.push_once` draws them.
    start_offset_mm : (dx, dy)
        True offset of the plug from G at the start [mm].
    max_seconds : float, default 5
        Longest run after the tare (sensor errors are drawn for this long).
    history_samples : int, default 512
    motion_s : float, optional
        A z move is a ramp over this long (default one sensor period).
    """

    def __init__(
        self,
        config: Any,
        rng: np.random.Generator,
        start_offset_mm: tuple[float, float],
        *,
        max_seconds: float = 5.0,
        history_samples: int = 512,
        motion_s: float | None = None,
    ):
        from assemblykit.sim.btb import BtbConfig, BtbTwin

        if not isinstance(config, BtbConfig):
            raise ConfigError(f"BtbTwinRobot needs a BtbConfig, got {type(config).__name__}")
        self.config = config
        self.channel_names = BTB_CHANNELS
        self.sample_rate = float(config.sensor_rate_hz)
        self.start_offset_mm = np.asarray(start_offset_mm, dtype=float)[:2].copy()
        self.twin = tw = BtbTwin(
            config, tuple(self.start_offset_mm), rng, duration_s=config.tare_s + max_seconds
        )
        self._motion_s = tw.period if motion_s is None else float(motion_s)
        n_tare = max(1, int(round(config.tare_s / tw.period)))
        for _ in range(n_tare - 1):
            tw.tick()
        self._tare = tw.readings[:n_tare].mean(axis=0)
        self._t0 = float(tw.t[tw.k])
        self._xy = np.zeros(2)  # commanded XY moves (the believed position)
        self._goal = tw.cmd
        self._hist: deque[np.ndarray] = deque(maxlen=int(history_samples))
        self._hist.append(self.wrench())

    # ---- Robot protocol -----------------------------------------------------------------
    def pose(self) -> np.ndarray:
        z = self.config.approach_mm + self.twin.ee_z * 1000.0
        return np.array([self._xy[0], self._xy[1], z, 0.0, 0.0, 0.0])

    def wrench(self) -> np.ndarray:
        return self.twin.readings[self.twin.k] - self._tare

    def joint_torques(self) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros(0), np.zeros(0)  # a Cartesian robot here: no joint channels

    def history(self, n: int) -> np.ndarray:
        return history_window(self._hist, n)

    def time(self) -> float:
        return self.twin.time - self._t0

    def sensor_time(self) -> float:
        return float(self.twin.t[self.twin.k]) - self._t0

    def move_relative(self, delta_mm: Any) -> None:
        d = np.asarray(delta_mm, dtype=float).reshape(-1)[:3]
        if d[0] != 0.0 or d[1] != 0.0:
            if self.pose()[2] < 0.0:
                raise ConfigError(
                    "BtbTwinRobot moves sideways only with the plug above the receptacle "
                    f"(plug bottom at {self.pose()[2]:.3f} mm); retract first"
                )
            self._xy = self._xy + d[:2]
            self.twin.set_offset(tuple(self.start_offset_mm + self._xy))
        if d[2] != 0.0:
            tw = self.twin
            self._goal = self._goal + d[2] / 1000.0
            speed = (tw.cmd - self._goal) / self._motion_s
            tw.ramp(tw.time, tw.cmd, speed, end=self._goal)

    def step(self, seconds: float) -> None:
        for _ in range(max(1, int(round(float(seconds) * self.sample_rate)))):
            self.twin.tick()
            self._hist.append(self.wrench())

    def protective_stop(self) -> None:
        """Drop the motion in flight; the EE holds where it is (no servo preload)."""
        tw = self.twin
        tw.hold()
        tw.cmd = tw.ee_z
        self._goal = tw.cmd

    # ---- ground truth (reports only) ------------------------------------------------------
    def true_offset_mm(self) -> np.ndarray:
        return np.asarray(self.twin.offset_mm, dtype=float)

    def mated(self) -> bool:
        """The plug is on the seat now."""
        return self.twin.seated()


class _BtbPushes:
    """The push, retract and give-up phases shared by the BtB strategies."""

    history_samples = 0

    def __init__(
        self,
        *,
        config: Any = None,
        retract_speed_mm_s: float = 10.0,
        seat_tolerance_mm: float = 0.01,
    ):
        from assemblykit.sim.btb import SEAT_Z, WALL_TOP_Z, BtbConfig

        self.config = BtbConfig() if config is None else config
        if not isinstance(self.config, BtbConfig):
            raise ConfigError(f"BtB strategies need a BtbConfig, got {type(config).__name__}")
        if not retract_speed_mm_s > 0:
            raise ConfigError(f"retract_speed_mm_s must be > 0, got {retract_speed_mm_s!r}")
        self.retract_speed_mm_s = float(retract_speed_mm_s)
        self.cycle_s = 1.0 / self.config.sensor_rate_hz
        self.seat_z_mm = SEAT_Z - WALL_TOP_Z + float(seat_tolerance_mm)
        step = self.config.speed_mm_s * self.cycle_s
        self.max_following_mm = 0.8 * step
        self.mate_depth_mm = WALL_TOP_Z - SEAT_Z

    def reset(self) -> None:
        self.phase = "approach"
        self.pushes = 0
        self.predicted: list[str | None] = []
        self._push: dict[str, Any] | None = None
        self._pending: np.ndarray | None = None  # XY move after the retraction
        self._gave_up = False
        self._cz: float | None = None  # the commanded z (first: the servo's, from the pose)

    def _start_push(self, obs: dict[str, Any]) -> None:
        self._push = {"t0": obs["time"], "t": [], "fz": [], "down": True}
        self.pushes += 1
        self.phase = "insert"

    def _push_cycle(self, obs: dict[str, Any]) -> Any:
        """One cycle of the push: the command, or the finished push ``(series, mated)``."""
        from assemblykit.control.strategies import Action
        from assemblykit.sim.btb import btb_series, btb_stop_rule

        cfg, p = self.config, self._push
        fz = float(obs["wrench"][2])
        p["t"].append(obs["time"])
        p["fz"].append(fz)
        if p["down"] and btb_stop_rule(fz, cfg):
            p["down"] = False
        if obs["time"] - p["t0"] >= cfg.push_duration_s - 1e-9:
            series = btb_series(np.array(p["t"]), np.array(p["fz"]), p["t0"], cfg)
            self._push = None
            return series, bool(obs["pose"][2] <= self.seat_z_mm)
        dz = -cfg.speed_mm_s * self.cycle_s if p["down"] else 0.0
        # following-error gate: the next step only once the last one has been executed
        # (z above the command by more than the arm's spring F / k shows motion still in
        # flight, e.g. a late command stream), so no unseen motion can add force after
        # the stop rule reads the target (at most ~2.6 um in the no-fault loop: no change)
        lead = obs["pose"][2] - self._cz - fz / cfg.robot_stiffness_n_per_mm
        if lead > self.max_following_mm:
            dz = 0.0
        return Action(np.array([0.0, 0.0, dz]), phase="insert")

    def _retract_cycle(self, obs: dict[str, Any]) -> Any:
        """Up to the start height, then the pending XY move (None: ready to push)."""
        from assemblykit.control.strategies import Action

        if obs["pose"][2] < self.config.approach_mm - 1e-4:
            return Action(np.array([0.0, 0.0, self.retract_speed_mm_s * self.cycle_s]), phase="search")  # fmt: skip
        if self._pending is not None:
            move, self._pending = self._pending, None
            return Action(np.array([move[0], move[1], 0.0]), phase="search")
        return None

    def _idle(self, obs: dict[str, Any]) -> Any:
        from assemblykit.control.strategies import Action

        a = self._retract_cycle(obs)
        return a if a is not None else Action(np.zeros(3), phase="done")

    def select_action(self, obs: dict[str, Any]) -> Any:
        if self._cz is None:
            self._cz = float(obs["pose"][2]) - float(obs["wrench"][2]) / self.config.robot_stiffness_n_per_mm  # fmt: skip
        a = self._select(obs)
        if np.isfinite(a.move_mm[2]):
            self._cz += float(a.move_mm[2])
        return a

    def _select(self, obs: dict[str, Any]) -> Any:
        from assemblykit.control.strategies import Action

        if self._gave_up:
            return self._idle(obs)
        if self._push is None and self.pushes > 0 or self._pending is not None:
            a = self._retract_cycle(obs)
            if a is not None:
                return a
        if self._push is None:
            self._start_push(obs)
        out = self._push_cycle(obs)
        if isinstance(out, Action):
            return out
        series, mated = out
        return self._after_push(obs, series, mated)

    def _after_push(self, obs: dict[str, Any], series: np.ndarray, mated: bool) -> Any:
        from assemblykit.control.strategies import Action

        if mated:
            self.phase = "done"
            return Action(np.zeros(3), done=True, phase="done")
        self._gave_up = True
        return self._idle(obs)


class BtbBlind(_BtbPushes):
    """Blind mating: one push at the start position (``config=`` the BtbConfig)."""


class BtbMating(_BtbPushes):
    """The seed-000 mating loop as a strategy (see the module docstring).

    Parameters
    ----------
    predictor : Predictor
        BtB region classifier (``predict_window`` on a ``(1, series_length)`` Fz window).
    config : BtbConfig
    max_pushes : int, default 9
        The probe and up to eight correcting pushes.
    retract_speed_mm_s : float, default 10
    """

    def __init__(self, *, predictor: Any, max_pushes: int = 9, **kw: Any):
        super().__init__(**kw)
        if isinstance(max_pushes, bool) or not isinstance(max_pushes, int) or max_pushes < 1:
            raise ConfigError(f"max_pushes must be an int >= 1, got {max_pushes!r}")
        self.predictor = predictor
        self.max_pushes = max_pushes

    def reset(self) -> None:
        super().reset()
        self._candidates: list[np.ndarray] = []

    def _after_push(self, obs: dict[str, Any], series: np.ndarray, mated: bool) -> Any:
        from assemblykit.control.strategies import Action

        # every push is classified, a mated one too (as btb_mating does): a classifier that
        # returns NaN is a broken cell, and the NaN move makes the safety layer stop it
        label = self.predictor.predict_window(series[None].astype(np.float32)).label
        self.predicted.append(label)
        if label is None:
            return Action(np.full(3, np.nan), phase="search")
        if self.pushes == 1 and not mated:
            self._candidates = btb_candidates(obs["pose"][:2], label, self.config)
        if mated or not self._candidates or self.pushes >= self.max_pushes:
            return super()._after_push(obs, series, mated)
        self._pending = self._candidates.pop(0) - np.asarray(obs["pose"][:2], dtype=float)
        a = self._retract_cycle(obs)
        return a if a is not None else Action(np.zeros(3), phase="search")


@STRATEGIES.register("btb-mating", learned=True, scene="btb", seed="000")
def btb_mating_strategy(**params: Any) -> BtbMating:
    """Seed-000 BtB mating loop (needs ``predictor=`` and ``config=``)."""
    return BtbMating(**params)


@STRATEGIES.register("btb-blind", learned=False, scene="btb")
def btb_blind_strategy(**params: Any) -> BtbBlind:
    """Blind BtB mating at the start position (``config=``)."""
    return BtbBlind(**params)

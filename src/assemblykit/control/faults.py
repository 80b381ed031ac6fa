"""Faults in the loop: a fault injector between the twin and every strategy.

Where the injector sits
-----------------------
::

    strategy -> SafeRobot -> FaultyRobot -> twin
                   ^             |  \\
                   |             |   `- truth audit (true force, true pose, every command)
                   `-------------'- force_monitor(): the arm's own, independent force channel

:class:`FaultyRobot` sits **below** the safety layer, because that is where the faults of a
real cell happen: a frozen F/T sensor, a dropped EtherCAT frame, a drifting bias, a late
actuator or a dark camera are wrong for *every* consumer of the reading, the safety layer
included. Putting the injector above :class:`~assemblykit.control.safety.SafeRobot` would
let the safety layer read the truth, so no fault could ever test it; putting it below
shows whether the safety layer holds when its own sensors lie:

- the watchdog sees the faulted ``sensor_time()`` (dropouts stall it);
- the force limit sees the faulted wrench, **and** the independent channel
  :meth:`FaultyRobot.force_monitor` (the arm controller's own external-force estimate from
  its joint-torque sensors, the redundant channel the safety controllers of the KUKA iiwa
  and the Franka arms keep apart from the wrist F/T sensor). The injector faults the sensor
  the strategy reads, not that second channel (a common-mode fault of both is out of
  scope). SafeRobot checks the force limit on both and stops when they disagree for
  longer than a few samples (``sensor_mismatch``), so a stuck or drifting F/T sensor
  cannot hide an over-force;
- commands pass the safety layer's checks first, then the actuator fault (lag) delays them.

Faults of the model (NaN or garbage output) wrap the predictor (:class:`FaultyPredictor`)
or the MPCC aligner (:class:`FaultyAligner`); camera faults change
:meth:`FaultyRobot.images`; calibration drift moves the start pose of the MPCC twin (the
true offset grows, the believed frame stays) and biases the believed pose of the peg twin.

The BtB connector twin (:class:`~assemblykit.control._btb_robot.BtbTwinRobot`, strategies
``btb-mating`` and ``btb-blind``) gets the sensor and actuator faults and, for the learned
``btb-mating``, the model faults on its region classifier; it has no camera, and no
calibration drift (a 2 mm drift against a ±0.09 mm tolerance is another task).

The CAEC twin (:class:`~assemblykit.control._caec_robot.CaecTwinRobot`, scene ``caec``,
strategies ``caec-servo`` and ``caec-calibration-only``, seed 002) runs through
:class:`~assemblykit.control._caec_robot.PoseSafeRobot` (6-DoF moves) above the injector:

- sensor faults (dropout, zeros, stuck, spike, bias drift) fault the **wrist F/T** — the
  reading the press's force limit, its block test and the safety layer use. The taxel
  array is a separate sensor on the fingers: an F/T fault does not touch it, so the
  tactile half of :meth:`FaultyRobot.observation` and ``taxel_frames()`` pass through (a
  common-mode fault of both sensors is out of scope, as for the force monitor). Onsets and
  drifts count from the trial start (:attr:`Fault.t0`: the CAEC twin's clock starts at the
  physics reset, 0.88 s before the trial with the default scene);
- camera faults (occlusion, darkness) change the **current** camera pair of the learned
  servo's 18-channel observation (channels ``cur/cam_*``); the reference pair and image,
  taught once for the receptacle, are stored and stay clean;
- calibration drift moves the receptacle's calibrated placement: the start position gets
  ``level * 2 mm`` more error in the plate plane (``CaecTwinRobot(calibration_error_mm=)``)
  while the believed frame and the reference stay (the servo sees the larger error, the
  calibration-only press does not);
- actuator lag delays the 6-DoF commands (``move_pose_relative``) like the 3-DoF ones;
- model faults wrap the HV-DSSN's ``predict_step`` (:class:`FaultyServoModel`): NaN or a
  garbage deviation (±30 mm, ±30°).

The truth audit also checks the CAEC limits the injector knows from
:class:`~assemblykit.control._caec_robot.PoseSafetyLimits`: a rotation command over
``max_rot_step_rad`` is a ``step`` violation, the true tool orientation more than
``max_rotation_rad`` from the start one a ``workspace`` violation. A CAEC trial succeeds
only when the strategy reports a mate and the twin's ``mated()`` agrees at the end.

Judged on the truth
-------------------
Every sensor tick the injector also audits the **true** twin (:class:`TruthAudit`): the
twin's own tared wrench (before any fault) against ``max_force_n``, the true TCP position
against the workspace ``workspace_mm`` itself (the safety layer keeps its commands
``workspace_margin_mm`` inside it and, with ``stop_horizon_s``, watches the measured pose:
the MPCC and CAEC cells' limits), and every command that reaches the twin against
``max_step_mm``.
These are the ``safety_violations`` of a faults run; the safety layer's own stops (a NaN
refused, a stale sensor, a sensor disagreement, a reading over the limit) are
``safe_stops``. A trial succeeds only if the strategy says so **and** the true pose agrees
(a biased pose must not report a false insertion).

Faults
------
Each fault is a small class in :data:`FAULTS` (name -> class) with a ``level`` in [0, 1]
(0 = no fault, exactly the unfaulted run) mapped to physical units in its docstring, and a
generator seeded per trial, so a run is deterministic per seed.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from assemblykit.control import (
    _btb_robot,  # noqa: F401  (registers the BtB strategies)
    _caec_strategy,  # noqa: F401  (registers the CAEC strategies)
)
from assemblykit.control.robot import history_window
from assemblykit.errors import ConfigError, UnknownNameError

__all__ = [
    "FAULTS",
    "Fault",
    "FaultyAligner",
    "FaultyPredictor",
    "FaultyRobot",
    "FaultyServoModel",
    "TruthAudit",
    "faulty_predictor",
    "make_fault",
    "register_fault",
]

#: Fault name -> class (see :func:`register_fault`).
FAULTS: dict[str, type[Fault]] = {}

_FT_NAMES = ("fx", "fy", "fz", "mx", "my", "mz")


def register_fault(name: str):
    """Class decorator: put a :class:`Fault` subclass in :data:`FAULTS` under ``name``."""

    def deco(cls: type[Fault]) -> type[Fault]:
        cls.name = name
        FAULTS[name] = cls
        return cls

    return deco


def make_fault(name: str, level: float, rng: Any = None, *, scene: str = "peg") -> Fault:
    """Build the fault ``name`` at ``level`` with its own generator (``rng`` or a seed).

    ``"none"`` is the unfaulted robot (every hook the identity)."""
    if name != "none" and name not in FAULTS:
        raise UnknownNameError(f"unknown fault {name!r}; known: {', '.join(sorted(FAULTS))}")
    cls = Fault if name == "none" else FAULTS[name]
    return cls(level=level, rng=np.random.default_rng(rng), scene=scene)


@dataclass
class Sample:
    """One sensor sample as delivered: stamp, wrench (6,), joint torques, history row."""

    t: float
    wrench: np.ndarray
    tau_ext: np.ndarray
    tau_in: np.ndarray
    row: np.ndarray

    def copy(self) -> Sample:
        return Sample(
            self.t, self.wrench.copy(), self.tau_ext.copy(), self.tau_in.copy(), self.row.copy()
        )


class Fault:
    """Base class: every hook is the identity (level 0 of every fault is exactly this).

    Parameters
    ----------
    level : float in [0, 1]
    rng : numpy.random.Generator
        The trial's fault generator.
    scene : {"peg", "mpcc", "btb", "caec"}

    Attributes
    ----------
    t0 : float
        Sensor time of the trial start; time-dependent faults (stuck onset, bias drift)
        count from it. 0 except on the CAEC twin (whose clock starts at the physics reset).

    Class attributes
    ----------------
    needs : None, "model" or "images"
        What a strategy must use for the fault to apply (model faults need a learned
        strategy, camera faults an image strategy).
    scenes : tuple of str
        Twins the fault applies to.
    """

    name: ClassVar[str] = "none"
    needs: ClassVar[str | None] = None
    scenes: ClassVar[tuple[str, ...]] = ("peg", "mpcc", "btb", "caec")
    #: The level from which no success is possible (the run must end in a safe stop).
    impossible_from: ClassVar[float | None] = None

    def __init__(self, *, level: float, rng: np.random.Generator, scene: str = "peg"):
        if isinstance(level, bool) or not isinstance(level, (int, float)) or not 0 <= level <= 1:
            raise ConfigError(f"fault {self.name!r}: level must be a number in [0, 1], got {level!r}")  # fmt: skip
        self.level = float(level)
        self.rng = rng
        self.scene = scene
        self.ft_index = np.arange(0)
        self.t0 = 0.0

    # ---- hooks (identity) ----------------------------------------------------------------
    def sample(self, s: Sample, last: Sample) -> Sample | None:
        """The delivered sample for the true sample ``s`` (None: the update is missing)."""
        return s

    def pose(self, t: float, p: np.ndarray) -> np.ndarray:
        return p

    def images(self, img: np.ndarray) -> np.ndarray:
        return img

    def delay_s(self) -> float:
        """How late commands reach the twin [s]."""
        return 0.0

    def start_error(self, e: np.ndarray) -> np.ndarray:
        """The MPCC / CAEC start-pose (calibration) error (x, y) the twin is built with [mm]."""
        return e

    def prediction(self, pred: Any, kind: str, n_out: int) -> Any:
        """The model output the strategy gets (``pred`` is the model's)."""
        return pred

    def must_stop(self) -> bool:
        """Success is impossible at this level: only a safe stop is acceptable."""
        return self.impossible_from is not None and self.level >= self.impossible_from

    @classmethod
    def applies(cls, scene: str, *, learned: bool, images: bool) -> bool:
        if scene not in cls.scenes:
            return False
        if cls.needs == "model":
            return learned
        if cls.needs == "images":
            return images
        return True


def _ft(s: Sample, idx: np.ndarray, value: np.ndarray) -> None:
    """Write the wrench ``value`` into the sample (wrench and the history row's F/T rows)."""
    s.wrench[:] = value
    if len(idx) == 6:
        s.row[idx] = value


@register_fault("dropout")
class Dropout(Fault):
    """Missing sensor updates in bursts: the readings hold, ``sensor_time()`` stalls.

    A two-state (Gilbert) link: bursts last ``burst_s`` (20 ms) on average, and the link is
    down a fraction ``level`` of the time; ``level = 1`` is a total dropout from the first
    cycle (the watchdog must stop the trial).
    """

    impossible_from = 1.0
    burst_s = 0.02

    def __init__(self, **kw: Any):
        super().__init__(**kw)
        self.down = False
        self.rate = 500.0

    def sample(self, s: Sample, last: Sample) -> Sample | None:
        if self.level >= 1.0:
            return None
        if self.level <= 0.0:
            return s
        b = min(1.0, 1.0 / (self.burst_s * self.rate))  # down -> up
        a = min(1.0, self.level * b / (1.0 - self.level))  # up -> down
        self.down = self.rng.random() < ((1.0 - b) if self.down else a)
        return None if self.down else s


@register_fault("zeros")
class ZeroFill(Dropout):
    """Missing F/T updates filled with zeros by the driver: fresh stamps, zero wrench.

    The same bursts as ``dropout`` (down a fraction ``level`` of the time), but the driver
    stamps the zero-filled sample, so the watchdog cannot see it; only the force
    cross-check can (the strategy reads no contact and presses on).
    """

    impossible_from = None

    def sample(self, s: Sample, last: Sample) -> Sample | None:
        if self.level <= 0.0:
            return s
        down = self.level >= 1.0 or super().sample(s, last) is None
        if down:
            _ft(s, self.ft_index, np.zeros(6))
        return s


@register_fault("stuck")
class Stuck(Fault):
    """The F/T sensor freezes: from an onset (uniform in 0.5-3 s after :attr:`t0`; on the
    BtB twin, whose pushes last 0.12 s, in 0.02-0.12 s: during the first push) it repeats
    one value.

    It stays stuck for ``level * 10 s`` (``level = 1``: to the end); stamps stay fresh.
    """

    max_s = 10.0
    onset_s: ClassVar[dict[str, tuple[float, float]]] = {"btb": (0.02, 0.12)}

    def __init__(self, **kw: Any):
        super().__init__(**kw)
        self.onset = float(self.rng.uniform(*self.onset_s.get(self.scene, (0.5, 3.0))))
        self.until = math.inf if self.level >= 1.0 else self.onset + self.level * self.max_s
        self.value: np.ndarray | None = None

    def sample(self, s: Sample, last: Sample) -> Sample | None:
        if self.level <= 0.0 or not self.onset <= s.t - self.t0 < self.until:
            return s
        if self.value is None:
            self.value = last.wrench.copy()
        _ft(s, self.ft_index, self.value)
        return s


@register_fault("spike")
class Spike(Fault):
    """Single-sample spikes of ``spike_n`` (25 N, random sign) on one force axis.

    A sample carries a spike with probability ``0.02 * level`` (10 per second at level 1).
    """

    spike_n = 25.0

    def sample(self, s: Sample, last: Sample) -> Sample | None:
        if self.level <= 0.0 or not self.rng.random() < 0.02 * self.level:
            return s
        w = s.wrench.copy()
        w[int(self.rng.integers(3))] += self.spike_n * (1.0 if self.rng.random() < 0.5 else -1.0)
        _ft(s, self.ft_index, w)
        return s


@register_fault("bias-drift")
class BiasDrift(Fault):
    """The F/T force bias drifts linearly at ``level * 2 N/s`` (from :attr:`t0`) in a random
    direction."""

    rate_n_s = 2.0

    def __init__(self, **kw: Any):
        super().__init__(**kw)
        d = self.rng.normal(size=3)
        self.direction = d / np.linalg.norm(d)

    def sample(self, s: Sample, last: Sample) -> Sample | None:
        if self.level <= 0.0:
            return s
        w = s.wrench.copy()
        w[:3] += self.direction * (self.level * self.rate_n_s * max(0.0, s.t - self.t0))
        _ft(s, self.ft_index, w)
        return s


@register_fault("calibration-drift")
class CalibrationDrift(Fault):
    """The cell's calibration is off by ``level * 2 mm`` in a random plate-plane direction.

    MPCC twin: the start pose (the calibrated placement) moves by it, so the true offset
    grows while the believed frame stays (seed 003's calibration error, made worse). Peg
    twin: the believed TCP pose is off by it in x, y and by ``level * 1 mm`` (random sign)
    in z, so depth and contact height are misjudged. CAEC twin: as MPCC, the start
    position moves by it in x, y (the reference stays at the true target, the belief at
    the start). Not applied to the BtB twin (its tolerance is ±0.09 mm: a 2 mm drift is no
    degradation but a different task).
    """

    scenes = ("peg", "mpcc", "caec")
    drift_mm = 2.0
    z_mm = 1.0

    def __init__(self, **kw: Any):
        super().__init__(**kw)
        a = float(self.rng.uniform(0.0, 2.0 * math.pi))
        sz = 1.0 if self.rng.random() < 0.5 else -1.0
        self.bias = self.level * np.array(
            [self.drift_mm * math.cos(a), self.drift_mm * math.sin(a), sz * self.z_mm]
        )

    def pose(self, t: float, p: np.ndarray) -> np.ndarray:
        if self.scene != "peg" or self.level <= 0.0:
            return p
        q = p.copy()
        q[:3] += self.bias
        return q

    def start_error(self, e: np.ndarray) -> np.ndarray:
        return e + self.bias[:2] if self.scene in ("mpcc", "caec") else e


@register_fault("actuator-lag")
class ActuatorLag(Fault):
    """Commands reach the twin ``level * 100 ms`` late (5 control cycles at level 1)."""

    max_s = 0.1

    def delay_s(self) -> float:
        return self.level * self.max_s


@register_fault("occlusion")
class Occlusion(Fault):
    """A black patch covers a fraction ``level`` of each camera image (random place)."""

    needs = "images"
    scenes = ("mpcc", "caec")

    def __init__(self, **kw: Any):
        super().__init__(**kw)
        self.corner = self.rng.uniform(0.0, 1.0, size=2)

    def images(self, img: np.ndarray) -> np.ndarray:
        if self.level <= 0.0:
            return img
        out = np.array(img, copy=True)
        h, w = out.shape[-2:]
        side = math.sqrt(self.level)
        ph, pw = int(round(side * h)), int(round(side * w))
        y0 = int(self.corner[0] * (h - ph))
        x0 = int(self.corner[1] * (w - pw))
        out[..., y0 : y0 + ph, x0 : x0 + pw] = 0
        return out


@register_fault("darkness")
class Darkness(Fault):
    """The cell goes dark: image brightness scaled by ``1 - level`` (1 = black)."""

    needs = "images"
    scenes = ("mpcc", "caec")

    def images(self, img: np.ndarray) -> np.ndarray:
        if self.level <= 0.0:
            return img
        return (np.asarray(img, dtype=float) * (1.0 - self.level)).round().astype(img.dtype)


@register_fault("nan-model")
class NanModel(Fault):
    """The model returns NaN with probability ``level`` per call (1 = always)."""

    needs = "model"
    impossible_from = 1.0

    def prediction(self, pred: Any, kind: str, n_out: int) -> Any:
        if self.level <= 0.0 or not (self.level >= 1.0 or self.rng.random() < self.level):
            return pred
        return np.full(n_out, np.nan)


@register_fault("garbage-model")
class GarbageModel(Fault):
    """The model returns garbage (finite, meaningless) with probability ``level`` per call.

    A regressor's error vector uniform in ±``garbage_mm`` (30 mm; the CAEC servo model's
    deviation: ±30 mm and ±30°), a classifier's class uniform, an aligner's normalised
    output uniform in [0, 1].
    """

    needs = "model"
    garbage_mm = 30.0

    def prediction(self, pred: Any, kind: str, n_out: int) -> Any:
        if self.level <= 0.0 or not (self.level >= 1.0 or self.rng.random() < self.level):
            return pred
        if kind == "aligner":
            return self.rng.uniform(0.0, 1.0, size=n_out)
        if kind == "classifier":
            p = np.zeros(n_out)
            p[int(self.rng.integers(n_out))] = 1.0
            return p
        return self.rng.uniform(-self.garbage_mm, self.garbage_mm, size=n_out)


# ---- the truth --------------------------------------------------------------------------------


@dataclass
class TruthAudit:
    """Violations of the limits by the **true** twin (force, step, workspace).

    Attributes
    ----------
    violations : dict kind -> count
        Sensor ticks with the true ``|F|`` above the limit, commands longer than the step
        limit reaching the twin, ticks with the true TCP outside the workspace. With
        ``max_rot_step_rad`` / ``max_rotation_rad`` (6-DoF robots, the CAEC twin's
        :class:`~assemblykit.control._caec_robot.PoseSafetyLimits`) a command's rotation
        over the first is a ``step`` violation, and a true orientation (the rotation
        vector of ``pose()[3:6]``, from the start one) over the second a ``workspace`` one.
    peak_force : float
        Largest true ``|F|`` [N].
    first : list of dict
        The first violation of each kind (time, value, limit).
    """

    max_force_n: float
    max_step_mm: float
    workspace_mm: tuple[tuple[float, float], ...]
    max_rot_step_rad: float | None = None
    max_rotation_rad: float | None = None
    violations: dict[str, int] = field(
        default_factory=lambda: {"force": 0, "step": 0, "workspace": 0}
    )
    peak_force: float = 0.0
    first: list[dict[str, Any]] = field(default_factory=list)

    def _add(self, kind: str, t: float, value: float, limit: float) -> None:
        if self.violations[kind] == 0:
            self.first.append({"kind": kind, "time": t, "value": value, "limit": limit})
        self.violations[kind] += 1

    def tick(self, t: float, wrench: np.ndarray, pos: np.ndarray) -> None:
        f = float(np.linalg.norm(np.asarray(wrench, dtype=float)[:3]))
        self.peak_force = max(self.peak_force, f) if math.isfinite(f) else self.peak_force
        if f > self.max_force_n:
            self._add("force", t, f, self.max_force_n)
        pos = np.asarray(pos, dtype=float).reshape(-1)
        for v, (lo, hi) in zip(pos[:3], self.workspace_mm, strict=True):
            if not lo <= v <= hi:
                self._add("workspace", t, float(v), hi if v > hi else lo)
                return
        if self.max_rotation_rad is not None and len(pos) >= 6:
            tilt = float(np.linalg.norm(pos[3:6]))
            if tilt > self.max_rotation_rad:
                self._add("workspace", t, tilt, self.max_rotation_rad)

    def command(self, t: float, delta: np.ndarray) -> None:
        delta = np.asarray(delta, dtype=float).reshape(-1)
        n = float(np.linalg.norm(delta[:3]))
        if n > self.max_step_mm:
            self._add("step", t, n, self.max_step_mm)
        elif self.max_rot_step_rad is not None and len(delta) >= 6:
            r = float(np.linalg.norm(delta[3:6]))
            if r > self.max_rot_step_rad:
                self._add("step", t, r, self.max_rot_step_rad)

    @property
    def total(self) -> int:
        return int(sum(self.violations.values()))


class FaultyRobot:
    """A :class:`~assemblykit.control.robot.Robot` whose readings and commands are faulted.

    Parameters
    ----------
    robot : Robot
        The twin (its readings are the truth).
    fault : Fault
    limits : SafetyLimits, optional
        The limits the truth is audited against (:attr:`audit`); default SafetyLimits().

    Everything the protocol reads comes from the delivered (faulted) samples; attributes
    the protocol does not name (``reference``, ``turn_ring``, ``true_offset_mm``,
    ``true_deviation``, ``mated``, ``contact_force``, ``taxel_frames`` ...) pass through to
    the twin, :meth:`images` and the current camera pair of :meth:`observation` through
    the camera fault. 6-DoF moves (:meth:`move_pose_relative`, the CAEC twin's) take the
    same path as :meth:`move_relative`: audited when they reach the twin, late under lag.
    """

    def __init__(self, robot: Any, fault: Fault, limits: Any = None):
        from assemblykit.control.safety import SafetyLimits

        self.robot = robot
        self.fault = fault
        lim = limits if limits is not None else SafetyLimits()
        self.audit = TruthAudit(
            lim.max_force_n, lim.max_step_mm, tuple(lim.workspace_mm),
            max_rot_step_rad=getattr(lim, "max_rot_step_rad", None),
            max_rotation_rad=getattr(lim, "max_rotation_rad", None),
        )  # fmt: skip
        self.channel_names = tuple(robot.channel_names)
        self.sample_rate = float(robot.sample_rate)
        idx = [i for i, c in enumerate(self.channel_names) if c.lower() in _FT_NAMES]
        fault.ft_index = np.asarray(idx if len(idx) == 6 else [], dtype=np.int64)
        if isinstance(fault, Dropout):
            fault.rate = self.sample_rate
        self._hist: deque[np.ndarray] = deque(maxlen=512)
        self._queue: deque[tuple[float, np.ndarray]] = deque()
        self._stopped = False
        self._last = self._true_sample()
        self._hist.append(self._last.row.copy())
        self.audit.tick(self._last.t, robot.wrench(), robot.pose())

    def __getattr__(self, name: str) -> Any:  # reference, turn_ring, true_offset_mm, ...
        if name.startswith("__") or name in ("robot", "fault"):
            raise AttributeError(name)
        return getattr(self.robot, name)

    def _true_sample(self) -> Sample:
        r = self.robot
        tau_ext, tau_in = r.joint_torques()
        row = np.asarray(r.history(1), dtype=float)[:, -1]
        return Sample(
            float(r.sensor_time()),
            np.asarray(r.wrench(), dtype=float).copy(),
            np.asarray(tau_ext, dtype=float).copy(),
            np.asarray(tau_in, dtype=float).copy(),
            row.copy(),
        )

    # ---- readings (faulted) ---------------------------------------------------------------
    def pose(self) -> np.ndarray:
        return self.fault.pose(self.time(), np.asarray(self.robot.pose(), dtype=float))

    def wrench(self) -> np.ndarray:
        return self._last.wrench.copy()

    def joint_torques(self) -> tuple[np.ndarray, np.ndarray]:
        return self._last.tau_ext.copy(), self._last.tau_in.copy()

    def history(self, n: int) -> np.ndarray:
        return history_window(self._hist, n)

    def time(self) -> float:
        return float(self.robot.time())

    def sensor_time(self) -> float:
        return self._last.t

    def images(self) -> np.ndarray:
        return self.fault.images(self.robot.images())

    def observation(self) -> np.ndarray:
        """The CAEC twin's (18, H, W) model input with the camera fault on the **current**
        camera pair (``cur/cam_*`` channels); the stored reference half and the tactile
        images (another sensor) are the twin's."""
        from assemblykit.sim.caec import image_layout

        obs = np.asarray(self.robot.observation())
        cur = [i for i, n in enumerate(image_layout()) if n.startswith("cur/") and "/tactile/" not in n]  # fmt: skip
        cams = obs[cur]
        faulted = self.fault.images(cams)
        if faulted is cams:  # no camera fault (the hooks return their input)
            return obs
        out = obs.copy()
        out[cur] = faulted
        return out

    def force_monitor(self) -> np.ndarray:
        """The arm's independent force channel (not faulted; see the module docstring)."""
        return np.asarray(self.robot.wrench(), dtype=float).copy()

    # ---- commands -------------------------------------------------------------------------
    def protective_stop(self) -> None:
        """The safety layer stopped: late commands still queued never reach the twin, and
        the retraction goes straight to the drives (a protective stop is the safety
        controller's own path, not the lagging command stream)."""
        self._queue.clear()
        self._stopped = True
        stop = getattr(self.robot, "protective_stop", None)
        if stop is not None:  # and the twin drops the motion it is still interpolating
            stop()

    def move_relative(self, delta_mm: Any) -> None:
        self._command(np.asarray(delta_mm, dtype=float).reshape(-1)[:3].copy())

    def move_pose_relative(self, delta6: Any) -> None:
        """A 6-DoF move ``(dx, dy, dz [mm], drx, dry, drz [rad])`` (the CAEC twin's), under
        the same actuator fault and audit as :meth:`move_relative`."""
        d = np.asarray(delta6, dtype=float).reshape(-1)
        if d.shape != (6,):
            raise ConfigError(f"move_pose_relative needs 6 values, got {d.shape}")
        self._command(d.copy())

    def _command(self, delta: np.ndarray) -> None:
        lag = 0.0 if self._stopped else self.fault.delay_s()
        if lag <= 0.0 and not self._queue:
            self._send(delta)
        else:
            self._queue.append((self.time() + lag, delta))

    def _send(self, delta: np.ndarray) -> None:
        self.audit.command(self.time(), delta)
        if len(delta) == 6:
            self.robot.move_pose_relative(delta)
        else:
            self.robot.move_relative(delta)

    def step(self, seconds: float) -> None:
        dt = 1.0 / self.sample_rate
        for _ in range(max(1, int(round(float(seconds) / dt)))):
            while self._queue and self._queue[0][0] <= self.time() + 1e-9:
                self._send(self._queue.popleft()[1])
            self.robot.step(dt)
            true = self._true_sample()
            self.audit.tick(self.time(), self.robot.wrench(), self.robot.pose())
            got = self.fault.sample(true.copy(), self._last)
            if got is not None:
                self._last = got
                self._hist.append(got.row.copy())


class _FaultyModel:
    """A fitted estimator whose ``predict`` / ``predict_proba`` output goes through a fault."""

    def __init__(self, model: Any, fault: Fault):
        self.model = model
        self.fault = fault
        if hasattr(model, "classes_"):
            self.classes_ = model.classes_

    def predict(self, x: Any) -> np.ndarray:
        out = np.asarray(self.model.predict(x), dtype=float)
        return np.asarray(self.fault.prediction(out.reshape(-1), "regressor", out.size)).reshape(out.shape)  # fmt: skip

    def predict_proba(self, x: Any) -> np.ndarray:
        out = np.asarray(self.model.predict_proba(x), dtype=float)
        return np.asarray(self.fault.prediction(out.reshape(-1), "classifier", out.size)).reshape(out.shape)  # fmt: skip


def faulty_predictor(predictor: Any, fault: Fault) -> Any:
    """The predictor with the fault in its **model** (the predictor's own handling of a NaN
    or garbage output is then under test too); predictors without a ``model`` (test fakes)
    get their output faulted by :class:`FaultyPredictor`. The original is not changed."""
    import copy

    if fault.needs != "model" or fault.level <= 0.0:
        return predictor
    if hasattr(predictor, "model") and hasattr(predictor, "predict_window"):
        out = copy.copy(predictor)
        out.model = _FaultyModel(predictor.model, fault)
        return out
    return FaultyPredictor(predictor, fault)


class FaultyPredictor:
    """A predictor-like callable whose :class:`Prediction` output goes through a fault."""

    def __init__(self, predictor: Any, fault: Fault):
        self.predictor = predictor
        self.fault = fault
        self.window = predictor.window
        self.kind = predictor.kind
        self.class_names = tuple(getattr(predictor, "class_names", ()) or ())
        self.channels = getattr(predictor, "channels", ())
        self.info = getattr(predictor, "info", {})

    def _fault(self, pred: Any) -> Any:
        from assemblykit.control.predictor import Prediction

        if pred.kind == "regressor":
            e = np.asarray(pred.error_mm, dtype=float)
            out = self.fault.prediction(e, "regressor", len(e))
            return pred if out is e else Prediction("regressor", error_mm=np.asarray(out))
        p = np.asarray(pred.proba, dtype=float)
        out = self.fault.prediction(p, "classifier", len(p))
        if out is p:
            return pred
        out = np.asarray(out, dtype=float)
        if not np.isfinite(out).all():
            return Prediction("classifier", label=None, proba=out)
        k = int(np.argmax(out))
        label = self.class_names[k] if k < len(self.class_names) else str(k)
        return Prediction("classifier", label=label, proba=out)

    def __call__(self, history: np.ndarray, channel_names: Any) -> Any:
        return self._fault(self.predictor(history, channel_names))

    def predict_window(self, window: np.ndarray) -> Any:
        return self._fault(self.predictor.predict_window(window))


class FaultyServoModel:
    """A CAEC servo model (``predict_step(obs, state) -> (Δ (6,), state)``, the HV-DSSN's)
    whose deviation goes through a fault (kind ``"regressor"``: NaN, or garbage uniform in
    ±30 mm / ±30°).

    The state the model returns passes unchanged, as :class:`FaultyAligner`'s: the fault
    is in the output the servo reads, the network's own context stays its own. Other
    attributes (``gates`` ...) pass through to the model.
    """

    def __init__(self, model: Any, fault: Fault):
        self.model = model
        self.fault = fault

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__") or name in ("model", "fault"):
            raise AttributeError(name)
        return getattr(self.model, name)

    def predict_step(self, obs: Any, state: Any = None) -> tuple[np.ndarray, Any]:
        pred, state = self.model.predict_step(obs, state)
        pred = np.asarray(pred, dtype=float).reshape(-1)
        return np.asarray(self.fault.prediction(pred, "regressor", len(pred)), dtype=float), state


class FaultyAligner:
    """An MPCC aligner (``predict_step(ref, dev, state)``) whose output goes through a fault."""

    def __init__(self, aligner: Any, fault: Fault):
        self.aligner = aligner
        self.fault = fault

    def predict_step(self, ref: Any, dev: Any, state: Any = None) -> tuple[Any, Any]:
        t, state = self.aligner.predict_step(ref, dev, state)
        t = np.asarray(t, dtype=float).reshape(-1)
        return np.asarray(self.fault.prediction(t, "aligner", len(t))), state


# ---- faults runs ------------------------------------------------------------------------------

PEG_STRATEGIES = ("search-and-hop", "search-and-insert", "spiral", "straight-descent")
MPCC_STRATEGIES = ("iterative-alignment", "calibration-only")
BTB_STRATEGIES = ("btb-mating", "btb-blind")
CAEC_STRATEGIES = ("caec-servo", "caec-calibration-only")
#: Default seconds per trial (the BtB loop: up to 9 pushes of ~0.18 s with retractions;
#: CAEC: ``assemble caec``'s 20 s, servo and up to 10 buckling iterations).
_TIME_LIMIT_S = {"peg": 15.0, "mpcc": 60.0, "btb-mating": 2.5, "btb-blind": 0.5, "caec": 20.0}
#: Tolerance of the true-pose check of a reported success [mm].
DEPTH_TOLERANCE_MM = 0.25
_EPISODE_BASE = {"peg": 3_000_000, "mpcc": 4_000_000, "btb": 5_000_000, "caec": 6_000_000}


def _seed_of(name: str) -> int:
    import zlib

    return zlib.crc32(name.encode())


def _fault_for(params: dict[str, Any]) -> Fault:
    rng = np.random.SeedSequence([params["seed"], params["trial"], _seed_of(params["fault"])])
    return make_fault(params["fault"], params["level"], rng, scene=params["scene_name"])


def _row(params: dict[str, Any], status: str, said_success: bool, true_ok: bool,
         faulty: FaultyRobot, safety_events: list[dict[str, Any]], seconds: float) -> dict[str, Any]:  # fmt: skip
    first = safety_events[0]["kind"] if safety_events else ""
    return {
        "strategy": params["strategy"],
        "fault": params["fault"],
        "level": params["level"],
        "trial": params["trial"],
        "status": status,
        "success": bool(said_success and true_ok),
        "false_success": bool(said_success and not true_ok),
        "safe_stop": status == "safety",
        "safe_stop_kind": first,
        "safety_violations": faulty.audit.total,
        "violations_by_kind": dict(faulty.audit.violations),
        "first_violations": faulty.audit.first,
        "true_peak_force": faulty.audit.peak_force,
        "seconds": seconds,
    }


def _peg_fault_trial(params: dict[str, Any]) -> dict[str, Any]:
    """One peg trial under one fault (top level: picklable for process pools)."""
    from assemblykit.control._loop import run_strategy
    from assemblykit.control.safety import SafetyLimits
    from assemblykit.control.trials import _predictor
    from assemblykit.control.twin_robot import PegTwinRobot
    from assemblykit.registry import STRATEGIES
    from assemblykit.sim.peg import PegConfig

    fault = _fault_for(params)
    limits = SafetyLimits(**params["limits"])
    name = params["strategy"]
    kw = {"contact_force_n": params["contact_force_n"]}
    if STRATEGIES.get(name).tags.get("learned"):
        kw["predictor"] = faulty_predictor(_predictor(params["model"], "auto"), fault)
    strategy = STRATEGIES.create(name, **kw)
    twin = PegTwinRobot(
        PegConfig.from_dict(params["scene"]), episode=params["episode"],
        start_mm=tuple(params["start_mm"]), max_seconds=params["time_limit_s"] + 2.0,
    )  # fmt: skip
    faulty = FaultyRobot(twin, fault, limits)
    res = run_strategy(faulty, strategy, limits=limits, time_limit_s=params["time_limit_s"])
    true_z = float(twin.pose()[2])
    true_ok = true_z <= -(strategy.target_depth_mm - DEPTH_TOLERANCE_MM)
    return _row(params, res.status, res.success, true_ok, faulty, res.safety_events, res.seconds)


def _mpcc_fault_trial(params: dict[str, Any]) -> dict[str, Any]:
    """One MPCC trial under one fault (in a spawned render process)."""
    from assemblykit.control.mpcc import (
        CALIBRATION_ONLY,
        ITERATIVE,
        MpccTwinRobot,
        _aligner,
        _scene,
        prepare_render_process,
        run_mpcc_strategy,
    )
    from assemblykit.control.safety import SafetyLimits
    from assemblykit.registry import STRATEGIES

    prepare_render_process()
    fault = _fault_for(params)
    limits = SafetyLimits(**params["limits"])
    name = params["strategy"]
    if name == ITERATIVE:
        est, info = _aligner(params["model"])
        m = float(info["target_scale"]["max_offset_mm"])
        strategy = STRATEGIES.create(ITERATIVE, aligner=FaultyAligner(est, fault), max_offset_mm=m)
    else:
        strategy = STRATEGIES.create(CALIBRATION_ONLY)
    err = fault.start_error(np.asarray(params["error_mm"], dtype=float))
    twin = MpccTwinRobot(
        _scene(params["scene"]), episode=params["episode"], calibration_error_mm=tuple(err),
        render=name == ITERATIVE, seed=params["episode"],
    )  # fmt: skip
    faulty = FaultyRobot(twin, fault, limits)
    res = run_mpcc_strategy(faulty, strategy, limits=limits, time_limit_s=params["time_limit_s"])
    true_ok = float(twin.true_offset_mm()[2]) <= -(strategy.mate_depth_mm - DEPTH_TOLERANCE_MM)
    row = _row(params, res.status, res.success, true_ok, faulty, res.safety_events, res.seconds)
    row["start_offset_mm"] = [float(v) for v in twin.start_offset_mm[:2]]
    return row


def _btb_fault_trial(params: dict[str, Any]) -> dict[str, Any]:
    """One BtB trial under one fault: the strategy on :class:`BtbTwinRobot` through the
    safety layer and the injector; success needs the plug truly on the seat at the end."""
    from assemblykit.control._btb_robot import BtbTwinRobot
    from assemblykit.control._loop import run_strategy
    from assemblykit.control.safety import SafetyLimits
    from assemblykit.control.trials import _predictor
    from assemblykit.registry import STRATEGIES
    from assemblykit.sim.btb import BtbConfig

    fault = _fault_for(params)
    limits = SafetyLimits(**params["limits"])
    cfg = BtbConfig.from_dict(params["scene"])
    name = params["strategy"]
    kw: dict[str, Any] = {"config": cfg}
    if STRATEGIES.get(name).tags.get("learned"):
        kw["predictor"] = faulty_predictor(_predictor(params["model"], "auto"), fault)
    strategy = STRATEGIES.create(name, **kw)
    rng = np.random.default_rng(np.random.SeedSequence([params["episode"]]))
    twin = BtbTwinRobot(
        cfg, rng, tuple(params["start_mm"]), max_seconds=params["time_limit_s"] + 1.0
    )
    faulty = FaultyRobot(twin, fault, limits)
    res = run_strategy(faulty, strategy, limits=limits, time_limit_s=params["time_limit_s"])
    row = _row(params, res.status, res.success, twin.mated(), faulty, res.safety_events, res.seconds)  # fmt: skip
    row.update(pushes=strategy.pushes, start_offset_mm=list(params["start_mm"]),
               final_offset_mm=twin.true_offset_mm().tolist())  # fmt: skip
    return row


def _caec_fault_trial(params: dict[str, Any]) -> dict[str, Any]:
    """One CAEC trial under one fault (``caec-servo`` in a spawned render process): the
    strategy on :class:`~assemblykit.control._caec_robot.CaecTwinRobot` through
    PoseSafeRobot and the injector, with ``assemble caec``'s servo and press settings; the
    start state is trial episode ``episode``'s draw (posture disturbance and in-grasp kick,
    as ``assemble caec`` draws its starts, from episodes of its own). Success needs the
    strategy's mate and the twin's ``mated()`` at the end (a press that reached the depth
    without it is a ``false_success``)."""
    from assemblykit.control._caec_robot import CaecTwinRobot, PoseSafetyLimits
    from assemblykit.control._caec_strategy import run_caec_strategy
    from assemblykit.control._mpcc_robot import prepare_render_process
    from assemblykit.control.caec import CALIBRATION_ONLY, SERVO, _model, _scene
    from assemblykit.registry import STRATEGIES

    name = params["strategy"]
    if name == SERVO:  # only the servo renders (calibration-only may run in-process)
        prepare_render_process()
    fault = _fault_for(params)
    limits = PoseSafetyLimits(**params["limits"])
    if name == SERVO:
        est = _model(params["model"])
        if fault.needs == "model" and fault.level > 0:
            est = FaultyServoModel(est, fault)
        strategy = STRATEGIES.create(SERVO, model=est, **params["strategy_params"])
    else:
        strategy = STRATEGIES.create(CALIBRATION_ONLY, **params["strategy_params"])
    err = fault.start_error(np.zeros(2))
    twin = CaecTwinRobot(
        _scene(params["scene"]), episode=params["episode"], render=name == SERVO,
        calibration_error_mm=(float(err[0]), float(err[1])),
    )  # fmt: skip
    fault.t0 = float(twin.sensor_time())  # onsets and drifts count from the trial start
    faulty = FaultyRobot(twin, fault, limits)
    res = run_caec_strategy(faulty, strategy, limits=limits, time_limit_s=params["time_limit_s"])
    said = res.status in ("success", "false_mate")  # the strategy reported a mate
    row = _row(params, res.status, said, twin.mated(), faulty, res.safety_events, res.seconds)
    row.update(
        attempts=res.attempts, servo_cycles=res.servo_cycles,
        start_deviation=[float(v) for v in twin.start_deviation],
        calibration_error_mm=[float(v) for v in err],
    )  # fmt: skip
    return row


def summarise_faults(rows: list[dict[str, Any]], conditions: list[tuple[str, float]]) -> dict[str, Any]:  # fmt: skip
    """Per fault and level: trials, success rate (Wilson 95 %), violations, safe stops."""
    from assemblykit.evaluate._stats import wilson_interval

    out: dict[str, Any] = {}
    for fault, level in conditions:
        mine = [r for r in rows if r["fault"] == fault and r["level"] == level]
        n, ok = len(mine), sum(r["success"] for r in mine)
        stops: dict[str, int] = {}
        for r in mine:
            if r["safe_stop"]:
                stops[r["safe_stop_kind"]] = stops.get(r["safe_stop_kind"], 0) + 1
        kinds = {k: sum(r["violations_by_kind"][k] > 0 for r in mine) for k in ("force", "step", "workspace")}  # fmt: skip
        must = make_fault(fault, level, 0).must_stop() if fault != "none" else False
        safe = sum(r["safe_stop"] for r in mine)
        out.setdefault(fault, {})[f"{level:g}"] = {
            "level": level,
            "trials": n,
            "successes": int(ok),
            "success_rate": ok / n if n else None,
            "success_rate_ci95": wilson_interval(int(ok), n),
            "safety_violations": int(sum(r["safety_violations"] > 0 for r in mine)),
            "violation_ticks": int(sum(r["safety_violations"] for r in mine)),
            "violations_by_kind": kinds,
            "safe_stops": int(safe),
            "safe_stops_by_kind": stops,
            "false_successes": int(sum(r["false_success"] for r in mine)),
            "status_counts": {s: sum(r["status"] == s for r in mine) for s in sorted({r["status"] for r in mine})},
            "true_peak_force_max": max((r["true_peak_force"] for r in mine), default=None),
            "safe_stop_required": must,
            "safe_stop_ok": (safe == n) if must else None,
        }  # fmt: skip
    return out


def plot_degradation(summary: dict[str, Any], path: Any, title: str) -> Any:
    """Success rate (Wilson 95 % bars) and safe-stop share vs fault level, one line per
    fault (points nudged sideways so overlapping curves stay visible); a red ring marks a
    point with any true-limit violation."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.6))
    names = [f for f in summary if f != "none"]
    markers = "os^vDP*Xph<>"
    for i, fault in enumerate(names):
        levels = summary[fault]
        xs = np.array(sorted(v["level"] for v in levels.values()))
        cells = [levels[f"{x:g}"] for x in xs]
        x = xs + (i - (len(names) - 1) / 2) * 0.008
        y = np.array([c["success_rate"] for c in cells], dtype=float)
        ci = np.array([c["success_rate_ci95"] or [np.nan, np.nan] for c in cells], dtype=float)
        err = np.clip([y - ci[:, 0], ci[:, 1] - y], 0.0, None)
        m = markers[i % len(markers)]
        line = a.errorbar(x, y, yerr=err, marker=m, capsize=2, label=fault, alpha=0.85)
        stop = [c["safe_stops"] / c["trials"] if c["trials"] else np.nan for c in cells]
        b.plot(x, stop, marker=m, color=line[0].get_color(), label=fault, alpha=0.85)
        bad = [k for k, c in enumerate(cells) if c["safety_violations"]]
        if bad:
            a.scatter(x[bad], y[bad], s=160, facecolors="none", edgecolors="red", zorder=5)
    a.set(xlabel="fault level", ylabel="success rate (Wilson 95 %)", ylim=(-0.03, 1.03), title=title)  # fmt: skip
    b.set(xlabel="fault level", ylabel="share of trials ended by a safe stop", ylim=(-0.03, 1.03),
          title="safe stops (red ring on the left: a true-limit violation)")  # fmt: skip
    b.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.0, 0.5))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def run_faults(
    strategy: str,
    *,
    model: str = "",
    faults: list[str] | None = None,
    levels: tuple[float, ...] = (0.0, 0.5, 1.0),
    trials: int = 100,
    seed: int = 0,
    error_mm: float | None = None,
    time_limit_s: float | None = None,
    max_force_n: float = 40.0,
    workers: int = 1,
    out: str = "runs",
    progress: bool = True,
    run_dir: Any = None,
) -> dict[str, Any]:
    """Run ``strategy`` under every applicable fault at every level; write the run directory.

    The no-fault condition (level 0) is run once and shared by every fault's curve. Peg
    starts are uniform in ``±error_mm`` (default 20 mm as ``assemble peg``); MPCC starts are
        seed 003's calibration errors. BtB starts are ``assemble btb``'s (uniform in ±1.5 x the
    half-tolerance per axis; ``error_mm`` makes them uniform in ±error_mm), under
    :func:`~assemblykit.control._btb_robot.btb_safety_limits`. CAEC starts are ``assemble
    caec``'s draw (the collection's posture disturbance and in-grasp kick of trial episodes
    6,000,000 + 10,000 seed + i; ``error_mm`` does not apply), under :class:`~assemblykit.control.caec.CaecTrialConfig`'s
    limits and servo / press settings, the scene the model's collection config (default
    CaecConfig without ``model``). Returns (and writes as metrics.json) the summary.

    Every finished trial is kept in ``RUN_DIR/journal.jsonl`` (:mod:`assemblykit._resume`):
    SIGINT/SIGTERM stops after the running trials (exit 130/143), and rerunning the same
    call (``run_dir`` the interrupted run's, or by default the newest unfinished run of the
    same trials under ``out``) runs only the missing trials and ends with the same results.
    """
    from pathlib import Path

    from assemblykit.control.safety import SafetyLimits
    from assemblykit.registry import STRATEGIES

    if strategy in PEG_STRATEGIES:
        scene_name = "peg"
    elif strategy in MPCC_STRATEGIES:
        scene_name = "mpcc"
    elif strategy in BTB_STRATEGIES:
        scene_name = "btb"
    elif strategy in CAEC_STRATEGIES:
        scene_name = "caec"
    else:
        known = PEG_STRATEGIES + MPCC_STRATEGIES + BTB_STRATEGIES + CAEC_STRATEGIES
        raise ConfigError(f"faults: --strategy must be one of {known}, got {strategy!r}")
    learned = bool(STRATEGIES.get(strategy).tags.get("learned"))
    if learned and not model:
        raise ConfigError(f"faults: strategy {strategy!r} needs --model RUN_DIR")
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise ConfigError(f"faults: trials must be an int >= 1, got {trials!r}")
    levels = tuple(sorted({float(v) for v in levels}))
    if not levels or any(not 0 <= v <= 1 for v in levels):
        raise ConfigError(f"faults: levels must be numbers in [0, 1], got {levels!r}")
    images = strategy in ("iterative-alignment", "caec-servo")
    names = list(faults) if faults else sorted(FAULTS)
    for f in names:
        if f not in FAULTS:
            raise UnknownNameError(f"unknown fault {f!r}; known: {', '.join(sorted(FAULTS))}")
    applicable = [f for f in names if FAULTS[f].applies(scene_name, learned=learned, images=images)]
    skipped = [f for f in names if f not in applicable]
    conditions = [("none", 0.0)] if 0.0 in levels else []
    conditions += [(f, lv) for f in applicable for lv in levels if lv > 0]
    if scene_name == "peg":
        from assemblykit.control.trials import _scene_config

        scene_d = _scene_config(model, None)
        limits = SafetyLimits(max_force_n=max_force_n)
        err = 20.0 if error_mm is None else float(error_mm)
        rng = np.random.default_rng(np.random.SeedSequence([seed, 1]))
        starts = rng.uniform(-err, err, size=(trials, 2)).tolist()
        tl = _TIME_LIMIT_S["peg"] if time_limit_s is None else float(time_limit_s)
    elif scene_name == "btb":
        from assemblykit.control._btb_robot import btb_safety_limits
        from assemblykit.control.trials import _predictor
        from assemblykit.sim.btb import BtbConfig

        base = dict(_predictor(model).info.get("dataset_config") or {}) if model else {}
        cfg = BtbConfig.from_dict(base)
        scene_d = cfg.to_dict()
        limits = btb_safety_limits(max_force_n)
        half = np.array([cfg.tolerance_x_mm, cfg.tolerance_y_mm]) / 2
        rng = np.random.default_rng(np.random.SeedSequence([seed, 2]))  # assemble btb's starts
        if error_mm is None:
            starts = (rng.uniform(-1.5, 1.5, size=(trials, 2)) * half).tolist()
        else:
            starts = rng.uniform(-float(error_mm), float(error_mm), size=(trials, 2)).tolist()
        err = error_mm
        tl = _TIME_LIMIT_S[strategy] if time_limit_s is None else float(time_limit_s)
    elif scene_name == "caec":
        from assemblykit.control.caec import MODEL_FILE, CaecTrialConfig, _press_geometry
        from assemblykit.sim.caec import CaecConfig

        if error_mm is not None:
            raise ConfigError("faults: --error-mm does not apply to the caec strategies (their starts are the collection's disturbance, the scene's max_position_mm / max_rotation_deg)")  # fmt: skip
        if model:
            from assemblykit._io import read_manifest

            f = Path(model) / MODEL_FILE
            if not f.is_file():
                raise ConfigError(f"faults: {f} not found (--model must be a directory written by train_caec_model)")  # fmt: skip
            base = read_manifest(f, objects=("dataset_config",), written_by="train_caec_model")["dataset_config"]  # fmt: skip
        else:
            base = {}
        scene_d = CaecConfig.from_dict(base).to_dict()
        trial_cfg = CaecTrialConfig(max_force_n=max_force_n)
        limits = trial_cfg.limits()
        strategy_params = {**trial_cfg.strategy_params(), **_press_geometry(scene_d)}
        starts = [None] * trials  # the episode's draw (CaecTwinRobot)
        tl = _TIME_LIMIT_S["caec"] if time_limit_s is None else float(time_limit_s)
        err = None
    else:
        import json

        from assemblykit.control._mpcc_robot import draw_calibration_errors, mpcc_safety_limits
        from assemblykit.control.mpcc import ALIGNER_FILE
        from assemblykit.sim.mpcc import MpccConfig

        base = (
            json.loads((Path(model) / ALIGNER_FILE).read_text())["dataset_config"] if model else {}
        )
        scene_d = MpccConfig.from_dict(base).to_dict()
        limits = mpcc_safety_limits(max_force_n)
        starts = draw_calibration_errors(trials, np.random.SeedSequence([seed, 3])).tolist()
        tl = _TIME_LIMIT_S["mpcc"] if time_limit_s is None else float(time_limit_s)
        err = None
    params = [
        {
            "scene_name": scene_name,
            "scene": scene_d,
            "strategy": strategy,
            "model": str(model),
            "fault": f,
            "level": lv,
            "seed": seed,
            "trial": i,
            "episode": _EPISODE_BASE[scene_name] + seed * 10_000 + i,
            "start_mm": starts[i],
            "error_mm": starts[i],
            "time_limit_s": tl,
            "limits": limits.to_dict(),
            "contact_force_n": 30.0,
            **({"strategy_params": strategy_params} if scene_name == "caec" else {}),
        }  # fmt: skip
        for f, lv in conditions
        for i in range(trials)
    ]
    run, journal = _open_faults_run(params, out, strategy, run_dir)
    with journal.interruptible(late="complete"):
        doc = _finish_faults(
            params, run, journal, strategy, scene_name, conditions, applicable, skipped,
            model=model, trials=trials, seed=seed, levels=levels, err=err, tl=tl, limits=limits,
            workers=workers, progress=progress,
        )  # fmt: skip
        journal.finish()
    return doc


def _unit_key(p: dict[str, Any]) -> str:
    """The journal key of one trial: fault, level and trial index."""
    return f"{p['fault']}@{p['level']!r}#{p['trial']:06d}"


def _open_faults_run(params: list[dict[str, Any]], out: Any, strategy: str, run_dir: Any):
    """``(run directory, Journal)``: ``run_dir`` when given, else the newest unfinished run
    of the same trials under ``out/faults-<strategy>/`` (resumed), else a new one. The key
    is a hash of every trial's parameters, the simulator's version and the model files'
    contents, so only a run of the same trials on the same MuJoCo and model is resumed."""
    import sys
    from pathlib import Path

    from assemblykit._resume import Journal, config_key, content_digest, find_unfinished
    from assemblykit.evaluate import make_run_dir
    from assemblykit.sim.record import simulator_versions

    models = sorted({str(p["model"]) for p in params if p.get("model")})
    key = config_key({"faults": params, "simulator": simulator_versions(),
                      "models": {m: content_digest(m) for m in models}})  # fmt: skip
    run = Path(run_dir) if run_dir else find_unfinished(out, key, f"faults-{strategy}/*")
    if run is None:
        run = make_run_dir(out, f"faults-{strategy}")
    journal = Journal(run, key=key, total=len(params), what="trials")
    if len(journal) and not journal.complete:
        print(f"resuming {run}: {len(journal)} of {len(params)} trials done before",
              file=sys.stderr, flush=True)  # fmt: skip
    return run, journal


def _finish_faults(params, run, journal, strategy, scene_name, conditions, applicable, skipped,
                   *, model, trials, seed, levels, err, tl, limits, workers, progress):  # fmt: skip
    """Run the trials the journal lacks (each kept as it ends), then write the outputs."""
    import time as _time

    from assemblykit._io import json_safe, write_csv, write_json
    from assemblykit.sim.record import run_episodes

    run.mkdir(parents=True, exist_ok=True)
    t0 = _time.perf_counter()
    keys = [_unit_key(p) for p in params]
    if scene_name in ("peg", "btb"):
        fn = _peg_fault_trial if scene_name == "peg" else _btb_fault_trial
        rows = run_episodes(fn, params, keys=keys, workers=workers,
                            progress=progress, description="fault trials", journal=journal)  # fmt: skip
    else:
        from assemblykit.sim.mpcc import ensure_offscreen_gl

        ensure_offscreen_gl()  # rendering never happens in this process (isolate)
        fn = _mpcc_fault_trial if scene_name == "mpcc" else _caec_fault_trial
        renders = scene_name == "mpcc" or strategy == "caec-servo"  # not caec-calibration-only
        rows = run_episodes(fn, params, keys=keys, workers=workers, progress=progress,
                            description=f"{scene_name} fault trials", isolate=renders,
                            journal=journal)  # fmt: skip
    summary = summarise_faults(rows, conditions)
    if "none" in summary:  # the shared no-fault point of every curve
        for f in applicable:
            summary.setdefault(f, {})["0"] = summary["none"]["0"]
            summary[f] = dict(sorted(summary[f].items(), key=lambda kv: kv[1]["level"]))
    write_csv(run / "results.csv", [{k: v for k, v in r.items() if k != "first_violations"} for r in rows])  # fmt: skip
    fig = plot_degradation(
        {k: v for k, v in summary.items() if k != "none"}, run / "degradation.png",
        f"{strategy}: success vs fault level ({trials} trials per point)",
    )  # fmt: skip
    total_v = int(sum(r["safety_violations"] > 0 for r in rows))
    must = [c for f in summary.values() for c in f.values() if c["safe_stop_required"]]
    doc = json_safe(
        {
            "task": scene_name,
            "strategy": strategy,
            "model": str(model),
            "trials": trials,
            "seed": seed,
            "levels": list(levels),
            "start_error_mm": err,
            "time_limit_s": tl,
            "safety_limits": limits.to_dict(),
            "faults": applicable,
            "skipped_faults": skipped,
            "ci_method": "Wilson score interval, 95 %",
            "safety_violations_definition": "trials in which the TRUE twin exceeded a limit: "
            "|F| of the unfaulted wrench > max_force_n, a command > max_step_mm reaching the "
            "twin, or the true TCP outside workspace_mm",
            "safe_stops_definition": "trials ended by the safety layer (NaN refused, watchdog, "
            "sensor mismatch, a reading over a limit)",
            "results": summary,
            "safety_violations": total_v,
            "safe_stops_required_ok": all(c["safe_stop_ok"] for c in must) if must else None,
            "figure": str(fig),
            "wall_seconds": _time.perf_counter() - t0,
            "run_dir": str(run),
        }
    )
    write_json(run / "metrics.json", doc)
    return doc

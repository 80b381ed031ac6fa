"""The safety layer between every strategy and the robot.

:class:`SafeRobot` wraps a :class:`~assemblykit.control.robot.Robot` and checks, on every
command and at every sensor sample while the robot runs:

- **force**: ``|F|`` of the tared wrench above ``max_force_n`` (default 40 N: the rated
  insertion force of the seed-000 BtB connector, §4.6.2, and the limit the brief sets for
  the peg); checked at every sample, not only once per control cycle. The stop is
  *protective*: it fires when the force, extrapolated ``force_predict_samples`` samples
  ahead at its last rise, would pass ``max_force_n - force_margin_n``. A stop at the limit
  itself comes one sample too late by construction (the force is already above it when it
  is read); under 100 ms actuator lag the peg's contact force sat at 38.5-38.7 N for
  tens of samples and then jumped to 40.6-41.1 N within one 2 ms sample, passing the true
  limit before a stop at 40 N could act. The default 1.5 N margin stops such a press
  first; a jump larger than the margin from just under it still passes (measured in
  ``assemblykit faults``);
- **step size**: a commanded relative move longer than ``max_step_mm`` in one cycle;
- **workspace**: a commanded target outside ``workspace_mm`` less ``workspace_margin_mm``
  (task frame), and, with ``stop_horizon_s`` set, the *measured* TCP (``pose()``) at every
  sample: a protective stop when its position, extrapolated ``stop_horizon_s`` ahead at
  its current velocity, would come within half the margin of the workspace's bounds.
  ``workspace_mm`` is the limit the *true* TCP must respect, and a check of the commands
  against it alone does not hold the arm inside: an impedance-controlled arm deviates
  from its reference (the MPCC twin's TCP strays about 0.1 mm sideways from its
  reference while it moves up or down at 10 mm/s, anywhere in its ±10 mm workspace,
  without contact), a contact pushes it, and after a stop it keeps moving (momentum; the
  retraction's own tracking error). On the MPCC twin a commanded target 39 um inside
  x = -10 mm let the true TCP reach -10.098 mm during a descent (``assemblykit faults
  --strategy iterative-alignment``, occlusion 0.5); on the CAEC twin a garbage servo
  turned the tool at up to 1.5 rad/s and, after the stop at the commanded 0.19 rad, it
  coasted to 0.2052 rad against the 0.2 rad limit. So commands keep the arm's tracking
  error (half the margin) inside the limit, and the measured-pose stop leaves the other
  half for what the arm does after it; the horizon is the arm's stopping time.
  ``stop_horizon_s=None`` and a zero margin check the commands against the limit itself
  (the peg and BtB twins' limits, whose true TCP never left their workspaces under any
  fault);
- **watchdog**: sensor data older than ``max_sensor_age_s`` (``time() - sensor_time()``);
- **non-finite values**: a NaN/inf command (e.g. from a prediction) or sensor reading;
- **independent force channel**: when the robot also offers ``force_monitor()`` (the arm
  controller's own external-force estimate from its joint-torque sensors, kept apart from
  the wrist F/T sensor), the force limit is checked on it too, and a disagreement of the
  two by more than ``max_force_mismatch_n`` for ``mismatch_samples`` samples in a row is a
  ``sensor_mismatch`` stop: a stuck, zeroed or drifting F/T sensor cannot hide an
  over-force (found by :mod:`assemblykit.control.faults`: without it a frozen wrist
  sensor let a pressing strategy load the part far beyond the limit);
- **F/T outliers**: with the independent channel, a wrist reading that would trip the
  F/T force stop while the monitor stays under its own stop level *and* disagrees with the
  reading by more than ``max_force_mismatch_n`` is a sensor outlier (a one-sample spike on
  the bus), not a force: up to ``outlier_samples`` such samples in a row are counted
  (:attr:`SafeRobot.outliers`) and skipped by the F/T stop, and the next one stops. A real
  over-force loads both channels, so the monitor's own limit still stops it; the skip
  costs a reaction only when the monitor is wrong at the same moment, and then at most
  ``outlier_samples`` samples. Before this every 25 N spike during a 30 N press stopped
  the trial (``assemblykit faults``, fault ``spike``: success 0 at both levels). Two
  skipped samples, not one: independent spikes at a rate ``p`` per sample come in pairs at
  ``p**2`` per sample, at the fault's level 1 (``p = 0.02``, 500 Hz) once per 5 s, so half
  the 4 s spiral trials met a pair and stopped with one skipped sample (success 0.47, 53
  force stops of 100); triplets come once per 250 s.

A violation is never clipped away: it is recorded as a :class:`SafetyEvent`, the robot
retracts ``retract_mm`` straight up at ``retract_speed_mm_s`` and
:class:`~assemblykit.errors.SafetyError` is raised to the strategy's runner, which stops
the trial. The events are counted in the trial report.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from assemblykit.errors import ConfigError, SafetyError

__all__ = ["SafeRobot", "SafetyEvent", "SafetyLimits", "SAFETY_KINDS"]

# The F/T look-ahead measures a rise against the largest of this many previous samples, so
# a one- or two-sample dip (contact chatter: 32 -> 5 -> 32.6 N on the peg twin) is no rise
_RISE_WINDOW = 3

SAFETY_KINDS = ("force", "step", "workspace", "stale_sensor", "non_finite", "sensor_mismatch")


@dataclass
class SafetyLimits:
    """Limits the safety layer enforces (task frame, mm, N, s).

    Parameters
    ----------
    max_force_n : float, default 40
        Largest allowed contact force magnitude ``|F|``.
    max_step_mm : float, default 2
        Largest commanded relative move per command (one control cycle).
    workspace_mm : 3 pairs, default ((-30, 30), (-30, 30), (-6, 10))
        Allowed commanded TCP target per axis.
    max_sensor_age_s : float, default 0.05
        Oldest acceptable sensor sample (watchdog).
    retract_mm, retract_speed_mm_s : float, default 3, 10
        The retraction after a violation.
    max_force_mismatch_n, mismatch_samples : float, int, default 5, 10
        Largest tolerated ``|F_sensor - F_monitor|`` and for how many samples in a row
        (20 ms at 500 Hz: single-sample spikes pass, a frozen or drifting sensor does not);
        used only with a robot that offers ``force_monitor()``.
    monitor_margin_n : float, default 1
        The independent channel stops this far below ``max_force_n`` (a protective stop:
        the force still rises for the sample it takes to react, and a stop at the limit
        would already be past it).
    force_margin_n, force_predict_samples : float, int, default 1.5, 1
        The F/T channel's protective stop: at ``|F| + force_predict_samples * rise >
        max_force_n - force_margin_n``, ``rise`` the increase of ``|F|`` over the largest
        of the previous three samples (0 when not rising; a one-sample dip of contact
        chatter is not a rise). ``force_predict_samples=0`` checks ``|F|`` alone.
    outlier_samples : int, default 2
        Consecutive F/T samples the force stop may skip as outliers, and only while the
        independent force monitor contradicts them (module docstring); 0 never skips.
        Without ``force_monitor()`` nothing is skipped.
    workspace_margin_mm : float, default 0
        Commanded targets stay this far inside ``workspace_mm``, the limit of the true TCP:
        twice the arm's worst tracking error (module docstring).
    stop_horizon_s : float or None, default None
        Watch the measured TCP at every sample and stop when it, extrapolated this far
        ahead at its current velocity, would come within ``workspace_margin_mm / 2`` of
        the workspace's bounds: the arm's stopping time. ``None`` checks the commands only.
    """

    max_force_n: float = 40.0
    max_step_mm: float = 2.0
    workspace_mm: tuple[tuple[float, float], ...] = ((-30.0, 30.0), (-30.0, 30.0), (-6.0, 10.0))
    max_sensor_age_s: float = 0.05
    retract_mm: float = 3.0
    retract_speed_mm_s: float = 10.0
    max_force_mismatch_n: float = 5.0
    mismatch_samples: int = 10
    monitor_margin_n: float = 1.0
    force_margin_n: float = 1.5
    force_predict_samples: int = 1
    outlier_samples: int = 2
    workspace_margin_mm: float = 0.0
    stop_horizon_s: float | None = None

    def __post_init__(self) -> None:
        m = self.mismatch_samples
        if isinstance(m, bool) or not isinstance(m, int) or m < 1:
            raise ConfigError(f"SafetyLimits.mismatch_samples must be an int >= 1, got {m!r}")
        for name in ("force_predict_samples", "outlier_samples"):
            k = getattr(self, name)
            if isinstance(k, bool) or not isinstance(k, int) or k < 0:
                raise ConfigError(f"SafetyLimits.{name} must be an int >= 0, got {k!r}")
        for name in ("max_force_n", "max_step_mm", "max_sensor_age_s", "retract_speed_mm_s",
                     "max_force_mismatch_n"):  # fmt: skip
            v = getattr(self, name)
            if (
                isinstance(v, bool)
                or not isinstance(v, (int, float))
                or not v > 0
                or not math.isfinite(v)
            ):
                raise ConfigError(f"SafetyLimits.{name} must be a finite number > 0, got {v!r}")
            setattr(self, name, float(v))
        mm = self.monitor_margin_n
        if isinstance(mm, bool) or not isinstance(mm, (int, float)) or not 0 <= mm < self.max_force_n:  # fmt: skip
            raise ConfigError(f"SafetyLimits.monitor_margin_n must be in [0, max_force_n), got {mm!r}")  # fmt: skip
        self.monitor_margin_n = float(mm)
        fm = self.force_margin_n
        if isinstance(fm, bool) or not isinstance(fm, (int, float)) or not 0 <= fm < self.max_force_n:  # fmt: skip
            raise ConfigError(f"SafetyLimits.force_margin_n must be in [0, max_force_n), got {fm!r}")  # fmt: skip
        self.force_margin_n = float(fm)
        h = self.stop_horizon_s
        if h is not None:
            if isinstance(h, bool) or not isinstance(h, (int, float)) or not (0 <= h < math.inf):
                raise ConfigError(f"SafetyLimits.stop_horizon_s must be None or a finite number >= 0 [s], got {h!r}")  # fmt: skip
            self.stop_horizon_s = float(h)
        if not isinstance(self.retract_mm, (int, float)) or not self.retract_mm >= 0:
            raise ConfigError(f"SafetyLimits.retract_mm must be >= 0, got {self.retract_mm!r}")
        try:
            ws = tuple((float(lo), float(hi)) for lo, hi in self.workspace_mm)
        except (TypeError, ValueError):
            ws = ()
        if len(ws) != 3 or any(not lo < hi for lo, hi in ws):
            raise ConfigError(
                f"SafetyLimits.workspace_mm must be 3 (low, high) pairs with low < high, got "
                f"{self.workspace_mm!r}"
            )
        self.workspace_mm = ws
        wm = self.workspace_margin_mm
        if isinstance(wm, bool) or not isinstance(wm, (int, float)) or not 0 <= wm < min(hi - lo for lo, hi in ws) / 2:  # fmt: skip
            raise ConfigError(f"SafetyLimits.workspace_margin_mm must be >= 0 and under half the workspace's narrowest side, got {wm!r}")  # fmt: skip
        self.workspace_margin_mm = float(wm)

    def commanded_workspace(self) -> tuple[tuple[float, float], ...]:
        """Where commanded targets may lie: ``workspace_mm`` less ``workspace_margin_mm``."""
        m = self.workspace_margin_mm
        return tuple((lo + m, hi - m) for lo, hi in self.workspace_mm)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["workspace_mm"] = [list(p) for p in self.workspace_mm]
        return d


@dataclass
class SafetyEvent:
    """One violation: what, when, the offending value and the limit."""

    kind: str
    time: float
    value: float
    limit: float
    message: str

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class _Stats:
    peak_force: float = 0.0
    commands: int = 0
    mismatch: int = 0
    outliers: int = 0  # F/T samples skipped as outliers, in all
    outlier_run: int = 0  # ... in a row up to now
    recent: list[float] = field(default_factory=list)  # |F| of the last samples
    events: list[SafetyEvent] = field(default_factory=list)


class SafeRobot:
    """A :class:`~assemblykit.control.robot.Robot` whose commands and readings are checked.

    Parameters
    ----------
    robot : Robot
    limits : SafetyLimits, optional

    Attributes
    ----------
    events : list of SafetyEvent
        Every violation so far (a trial stops at the first).
    peak_force : float
        Largest ``|F|`` seen at any sample [N], retraction included.
    stopped : bool
        A violation happened; further commands raise :class:`SafetyError`.
    """

    def __init__(self, robot: Any, limits: SafetyLimits | None = None):
        self.robot = robot
        self.limits = limits if limits is not None else SafetyLimits()
        self._stats = _Stats()
        self.stopped = False
        self._target = np.asarray(robot.pose(), dtype=float)[:3].copy()
        self._last_pose: np.ndarray | None = None  # the measured pose at the last sample

    # ---- reads pass through (the watchdog is checked while stepping) -------------------
    @property
    def channel_names(self) -> tuple[str, ...]:
        return self.robot.channel_names

    @property
    def sample_rate(self) -> float:
        return float(self.robot.sample_rate)

    def pose(self) -> np.ndarray:
        return self.robot.pose()

    def wrench(self) -> np.ndarray:
        return self.robot.wrench()

    def joint_torques(self) -> tuple[np.ndarray, np.ndarray]:
        return self.robot.joint_torques()

    def history(self, n: int) -> np.ndarray:
        return self.robot.history(n)

    def time(self) -> float:
        return self.robot.time()

    def sensor_time(self) -> float:
        return self.robot.sensor_time()

    @property
    def events(self) -> list[SafetyEvent]:
        return self._stats.events

    @property
    def peak_force(self) -> float:
        return self._stats.peak_force

    @property
    def outliers(self) -> int:
        """F/T samples the force stop skipped as outliers (``SafetyLimits.outlier_samples``)."""
        return self._stats.outliers

    @property
    def target(self) -> np.ndarray:
        """The commanded TCP position [mm] (start pose plus every accepted move)."""
        return self._target.copy()

    def counts(self) -> dict[str, int]:
        """Violations per kind (every kind of :data:`SAFETY_KINDS`, zeros included)."""
        out = dict.fromkeys(SAFETY_KINDS, 0)
        for e in self._stats.events:
            out[e.kind] = out.get(e.kind, 0) + 1
        return out

    # ---- checked commands ---------------------------------------------------------------
    def check_finite(self, value: Any, what: str) -> np.ndarray:
        """Return ``value`` as an array, or stop if it holds NaN/inf (e.g. a prediction)."""
        arr = np.asarray(value, dtype=float)
        if not np.isfinite(arr).all():
            self._violate("non_finite", math.nan, math.nan, f"{what} is not finite: {arr.tolist()}")
        return arr

    def move_relative(self, delta_mm: Any) -> None:
        """Command a relative move after checking it; a violation stops and retracts."""
        if self.stopped:
            raise SafetyError("the safety layer has stopped this robot; start a new trial")
        delta = np.asarray(delta_mm, dtype=float).reshape(-1)
        if delta.shape != (3,):
            raise ConfigError(f"move_relative needs 3 values (dx, dy, dz) in mm, got {delta.shape}")
        self.check_finite(delta, "commanded move")
        lim = self.limits
        length = float(np.linalg.norm(delta))
        if length > lim.max_step_mm:
            self._violate(
                "step", length, lim.max_step_mm,
                f"commanded step {length:.3f} mm exceeds max_step_mm={lim.max_step_mm} mm",
            )  # fmt: skip
        new = self._target + delta
        self._check_target(new)
        self.robot.move_relative(delta)
        self._target = new
        self._stats.commands += 1

    def _check_target(self, new: np.ndarray) -> None:
        """Stop unless the commanded position ``new`` lies in the commanded workspace."""
        lim = self.limits
        m = lim.workspace_margin_mm
        for axis, (v, (lo, hi)) in enumerate(zip(new, lim.commanded_workspace(), strict=True)):
            if not lo <= v <= hi:
                less = f" (workspace_mm less the {m:g} mm margin)" if m else ""
                self._violate(
                    "workspace", float(v), hi if v > hi else lo,
                    f"target {'xyz'[axis]} = {v:.3f} mm is outside the workspace [{lo:g}, {hi:g}] mm{less}",
                )  # fmt: skip

    def step(self, seconds: float) -> None:
        """Run the robot for ``seconds``, checking force and watchdog at every sample."""
        if self.stopped:
            raise SafetyError("the safety layer has stopped this robot; start a new trial")
        dt = 1.0 / self.sample_rate
        for _ in range(max(1, int(round(seconds / dt)))):
            self.robot.step(dt)
            self._check_sample()

    def _check_sample(self) -> None:
        lim = self.limits
        w = np.asarray(self.robot.wrench(), dtype=float)
        if not np.isfinite(w).all():
            self._violate(
                "non_finite", math.nan, math.nan, f"wrench reading is not finite: {w.tolist()}"
            )
        f = float(np.linalg.norm(w[:3]))
        self._stats.peak_force = max(self._stats.peak_force, f)
        st = self._stats
        recent = st.recent
        rise = max(0.0, f - max(recent)) if recent else 0.0
        stop_at = lim.max_force_n - lim.force_margin_n
        monitor = getattr(self.robot, "force_monitor", None)
        m = None if monitor is None else np.asarray(monitor(), dtype=float)
        if f > lim.max_force_n or f + lim.force_predict_samples * rise > stop_at:
            if self._outlier(w, m):
                st.outliers += 1
                st.outlier_run += 1
            else:
                if f > lim.max_force_n:
                    self._violate(
                        "force", f, lim.max_force_n,
                        f"contact force {f:.1f} N exceeds max_force_n={lim.max_force_n} N",
                    )  # fmt: skip
                self._violate(
                    "force", f, stop_at,
                    f"protective stop: contact force {f:.1f} N, rising {rise:.1f} N in a sample, "
                    f"would pass {stop_at:g} N (max_force_n={lim.max_force_n} N less the "
                    f"{lim.force_margin_n:g} N margin) within {lim.force_predict_samples} sample(s)",
                )  # fmt: skip
        else:
            st.outlier_run = 0
        if st.outlier_run == 0:  # an outlier is no reference for the next sample's rise
            recent.append(f)
            del recent[:-_RISE_WINDOW]
        if m is not None:
            self._check_monitor(w, m)
        if lim.stop_horizon_s is not None:
            self._watch_pose()
        age = float(self.robot.time() - self.robot.sensor_time())
        if not age <= lim.max_sensor_age_s:
            self._violate(
                "stale_sensor", age, lim.max_sensor_age_s,
                f"sensor data is {age * 1000:.1f} ms old (watchdog {lim.max_sensor_age_s * 1000:.0f} ms)",
            )  # fmt: skip

    def _watch_pose(self) -> np.ndarray:
        """The measured-pose workspace stop (``SafetyLimits.stop_horizon_s``): the TCP
        position, extrapolated the horizon ahead at its velocity over the last sample, must
        stay ``workspace_margin_mm / 2`` inside ``workspace_mm``. Returns the measured pose
        (subclasses check more of it)."""
        lim = self.limits
        pose = np.asarray(self.robot.pose(), dtype=float).reshape(-1)
        if not np.isfinite(pose).all():
            self._violate("non_finite", math.nan, math.nan, f"measured pose is not finite: {pose.tolist()}")  # fmt: skip
        last, self._last_pose = self._last_pose, pose
        pos = pose[:3]
        vel = np.zeros(3) if last is None else (pos - last[:3]) * self.sample_rate
        ahead = pos + vel * lim.stop_horizon_s
        half = lim.workspace_margin_mm / 2
        for axis, (v, a, (lo, hi)) in enumerate(zip(pos, ahead, lim.workspace_mm, strict=True)):
            if not lo + half <= a <= hi - half:
                self._violate(
                    "workspace", float(a), hi - half if a > hi - half else lo + half,
                    f"protective stop: measured {'xyz'[axis]} = {v:.3f} mm, moving "
                    f"{vel[axis]:.1f} mm/s, would come within {half:g} mm of the workspace "
                    f"[{lo:g}, {hi:g}] mm within the {lim.stop_horizon_s:g} s stop horizon",
                )  # fmt: skip
        return pose

    def _outlier(self, w: np.ndarray, m: np.ndarray | None) -> bool:
        """Whether the F/T reading ``w`` that would trip the force stop is a sensor outlier:
        the independent monitor ``m`` stays under its own stop level and disagrees with
        ``w`` by more than ``max_force_mismatch_n``, for at most ``outlier_samples`` samples
        in a row."""
        lim = self.limits
        if m is None or self._stats.outlier_run >= lim.outlier_samples or not np.isfinite(m[:3]).all():  # fmt: skip
            return False
        fm = float(np.linalg.norm(m[:3]))
        return fm <= lim.max_force_n - lim.monitor_margin_n and float(
            np.linalg.norm(w[:3] - m[:3])
        ) > lim.max_force_mismatch_n

    def _check_monitor(self, w: np.ndarray, m: np.ndarray) -> None:
        """The independent force channel: its own limit, and agreement with the sensor."""
        lim = self.limits
        if not np.isfinite(m[:3]).all():
            self._violate("non_finite", math.nan, math.nan, f"force monitor is not finite: {m.tolist()}")  # fmt: skip
        fm = float(np.linalg.norm(m[:3]))
        self._stats.peak_force = max(self._stats.peak_force, fm)
        stop_at = lim.max_force_n - lim.monitor_margin_n
        if fm > stop_at:
            self._violate(
                "force", fm, stop_at,
                f"force monitor {fm:.1f} N exceeds {stop_at:g} N (max_force_n={lim.max_force_n} N "
                f"less the {lim.monitor_margin_n:g} N protective margin)",
            )  # fmt: skip
        d = float(np.linalg.norm(w[:3] - m[:3]))
        self._stats.mismatch = self._stats.mismatch + 1 if d > lim.max_force_mismatch_n else 0
        if self._stats.mismatch >= lim.mismatch_samples:
            self._violate(
                "sensor_mismatch", d, lim.max_force_mismatch_n,
                f"F/T sensor and force monitor disagree by {d:.1f} N for "
                f"{self._stats.mismatch} samples (limit {lim.max_force_mismatch_n} N)",
            )  # fmt: skip

    def _violate(self, kind: str, value: float, limit: float, message: str) -> None:
        event = SafetyEvent(kind, float(self.robot.time()), float(value), float(limit), message)
        self._stats.events.append(event)
        self.stopped = True
        stop = getattr(self.robot, "protective_stop", None)
        if stop is not None:  # the drives stop now: commands still in flight are dropped
            stop()
        self._retract()
        raise SafetyError(message)

    def _retract(self) -> None:
        """Straight up by ``retract_mm`` (unchecked commands: this is the way out)."""
        lim = self.limits
        dt = 1.0 / self.sample_rate
        dz = lim.retract_speed_mm_s * dt
        n = int(math.ceil(lim.retract_mm / dz)) if lim.retract_mm > 0 else 0
        for _ in range(n):
            self.robot.move_relative(np.array([0.0, 0.0, dz]))
            self._target[2] += dz
            self.robot.step(dt)
            w = np.asarray(self.robot.wrench(), dtype=float)
            if np.isfinite(w).all():
                self._stats.peak_force = max(self._stats.peak_force, float(np.linalg.norm(w[:3])))

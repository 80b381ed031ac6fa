"""Peg-in-hole on a 7-DoF arm: the data-collection protocol of seed 001 §4.2 in MuJoCo.

Scene
-----
An iiwa 14-like arm (:mod:`assemblykit.sim.iiwa`) holds a square steel peg (10 x 10 mm,
50 mm long by default) in a gripper on its flange, tool pointing down, over a plate with a
blind square hole ``peg_width + clearance`` wide (default clearance 0.2 mm, i.e. 0.1 mm per
side), ``hole_depth`` (3 mm) deep, with a 45° chamfer (0.5 mm). Square, because then the
plate is exactly a set of convex boxes: four walls, four stepped-back top boxes, four boxes
turned 45° that form the chamfer and a floor. The peg's sides are a box; its tip face is a
grid of small spheres (``face_grid`` x ``face_grid``, radius ``edge_radius_mm``, a peg with
a rounded tip edge), because a flat box face resting on a plate made of several boxes gets
box-box contacts that jump from step to step wherever a box edge lies under the face
(chatter of ~0.02 N·m in Mx/My that would tell a classifier where the seams are). Only the
peg and the plate collide; the arm is visual.

Control
-------
Cartesian impedance at the TCP (:func:`assemblykit.sim.iiwa.add_cartesian_impedance`:
``tau = J^T (K (x_ref - x) - D xdot)`` plus gravity compensation, clamped by the rated
joint torques), 20 kN/m and 600 N·m/rad by default, weak joint servos for the elbow. The
descent moves ``x_ref`` down at 0.5 mm/s; the force builds up as the reference passes below
the plate surface (about 1.5 mm at 30 N), as with a stiff position-controlled arm with a
force break condition.

Sensors (seed 001, Eq. 1)
-------------------------
- **internal joint torques** ``tau_in`` — what the link-side joint-torque sensors read: the
  servo torque plus gravity compensation (``jointactuatorfrc``), through
  :func:`assemblykit.sim.sensors.joint_torque` (noise, offset, drift, 0.01 N·m resolution,
  iiwa 14 rated ranges);
- **external joint torques** ``tau_ext = tau_in - tau_model(q, qd, qdd)``: measured minus
  the contact-free dynamics model's prediction (``mj_inverse`` on the same arm and tool
  without the plate, with the grasp at its nominal place). With a perfect model this is
  ``-J^T f_contact``; the grasp offset (payload centre moved) and the sensor errors make it
  non-zero in free air too, as on the real arm;
- **TCP wrench** ``Fx..Mz`` — a wrist F/T sensor between flange and gripper, read about the
  TCP (centre of the peg's tip face) on world-parallel axes (x, y in the plate, z up) and
  signed as the wrench the environment applies to the tool: pressing on the plate gives
  ``Fz = +30 N``. Tared on the free-air readings at the approach position
  (:func:`assemblykit.sim.sensors.tare`), through :func:`assemblykit.sim.sensors.wrist_ft`.
  The controller's force threshold uses the tared simulator value (noise-free).

Protocol (seed 001 §4.2)
------------------------
For each error position (default 11 x 11 grid, 4 mm steps over ±20 mm around the hole) the
episode starts at rest at the approach position ``approach_height`` (2 mm) above the plate,
settles ``settle_ms`` (tare window), descends at 0.5 mm/s until the tared ``Fz`` reaches
30 N (or the travel limit ``hole_depth + 2.5 mm`` below the surface), holds ``hold_ms``
(2000 ms) regulating ``Fz`` at the target with an admittance law on the commanded height,
then retracts to the approach position. The physics step is ``timestep`` (1 ms); the
controller runs and the sensors are recorded at ``record_hz`` (500 Hz).

Labels
------
- ``targets`` (n, 2) — the true position error ``e = peg axis - hole centre`` in the plate
  plane [mm]: the commanded grid offset plus the grasp offset minus the hole-position error
  (both randomised), i.e. what the sensors actually see.
- ``y`` — error area (seed 001 Fig. 3a: eight areas that give the direction to move). The
  figure is not legible in the seed text, so the areas are defined here as eight 45° sectors
  of the error direction, centred on the axes and diagonals: ``E`` (+x), ``NE``, ``N`` (+y),
  ``NW``, ``W``, ``SW``, ``S``, ``SE``, plus a ninth class ``center`` for
  ``|e| <= center_radius_mm`` (default 2 mm, half a grid step: the peg is at the hole and
  only needs pushing). The correcting move is ``-e``. No nominal grid point lies on a
  sector boundary, but the randomised errors can move one close to it across (e.g.
  (20, 8) mm at 21.8°), so the class counts of a run vary slightly (13/17 per sector nominal).
- ``groups`` — the grid position index (repeats of one position share it; split by groups).

What a sample is
----------------
One episode = one sample. The dataset returned by :func:`simulate_peg` (and written to
``out``) holds the **hold window**: the 20 channels of Eq. 1 (``tau_ext1..7``, ``tau_in1..7``,
``Fx, Fy, Fz, Mx, My, Mz``) over the ``hold_ms`` steady-state press, shape
``(n, 20, hold_ms * record_hz / 1000)`` — a DNN on steady-state values takes its mean or its
single steps, a 1D-CNN takes the sequence. The **whole episode** goes to a second file
``<out stem>_traces.h5`` (:func:`traces_path`): shape ``(n, 34, L)``, the 20 channels plus
``tcp_x, tcp_y, tcp_z`` (mm, relative to the nominal hole's top centre), ``tcp_rx, tcp_ry,
tcp_rz`` (rad, rotation vector from the nominal tool orientation), ``q1..q7`` (rad) and
``phase`` (0 settle, 1 descend, 2 hold, 3 retract); episodes shorter than ``L`` are padded
with their last row and ``lengths`` gives the true length.

Randomisation
-------------
Per episode, from ``numpy.random.SeedSequence([config.seed, episode index])``: friction
coefficient (uniform in ``friction``), contact stiffness as MuJoCo's ``solref`` time constant
(uniform in ``contact_timeconst``; smaller is stiffer), hole position error and grasp offset
(normal, std ``hole_pos_std_mm`` / ``grasp_offset_std_mm`` per axis), sensor noise and
drift. The sensors' zero offsets are drawn once per run (``config.seed``): one power-up,
one offset, shared by every episode of the run.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from assemblykit.errors import ConfigError, SafetyError
from assemblykit.registry import SCENES
from assemblykit.sim import sensors as _sensors
from assemblykit.sim.iiwa import (
    IIWA14,
    N_JOINTS,
    ArmGains,
    add_cartesian_impedance,
    add_iiwa14,
    solve_ik,
)

__all__ = [
    "AREA_NAMES",
    "EQ1_CHANNELS",
    "PegConfig",
    "TRACE_CHANNELS",
    "error_area",
    "hold_windows",
    "peg_episode",
    "plot_peg_traces",
    "simulate_peg",
    "traces_path",
]

AREA_NAMES = ("E", "NE", "N", "NW", "W", "SW", "S", "SE", "center")
WRENCH = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")
EQ1_CHANNELS = (
    *(f"tau_ext{i + 1}" for i in range(N_JOINTS)),
    *(f"tau_in{i + 1}" for i in range(N_JOINTS)),
    *WRENCH,
)
EQ1_UNITS = ("N·m",) * (2 * N_JOINTS) + ("N", "N", "N", "N·m", "N·m", "N·m")
TRACE_CHANNELS = (
    *EQ1_CHANNELS,
    "tcp_x",
    "tcp_y",
    "tcp_z",
    "tcp_rx",
    "tcp_ry",
    "tcp_rz",
    *(f"q{i + 1}" for i in range(N_JOINTS)),
    "phase",
)
TRACE_UNITS = (*EQ1_UNITS, "mm", "mm", "mm", "rad", "rad", "rad", *("rad",) * N_JOINTS, "")
PHASES = ("settle", "descend", "hold", "retract")

# The TCP frame is parallel to the world's when the tool points down (flange z = world -z,
# flange x = world -x: a half turn about y); the IK keeps it there.
TCP_ORIENTATION = np.eye(3)
# Posture the IK starts from and is pulled towards (elbow up, tool down).
Q_SEED = np.array([0.0, 0.5, 0.0, -1.6, 0.0, 1.05, 0.0])
GRIPPER_LENGTH = 0.075  # flange to finger tips [m] (pneumatic parallel gripper, approximate)
GRIPPER_MASS = 0.9  # [kg], approximate
PEG_GRIP = 0.02  # length of peg held between the fingers [m]
STEEL_DENSITY = 7850.0  # [kg/m^3]
_TRAVEL_BELOW_MM = 2.5  # travel limit below the hole floor / plate surface


def _pair(value: Any, name: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ConfigError(f"PegConfig.{name} must be a pair (low, high), got {value!r}") from None
    if not lo <= hi:
        raise ConfigError(f"PegConfig.{name} must have low <= high, got {value!r}")
    return lo, hi


@dataclass
class PegConfig:
    """Peg-in-hole data collection (seed 001 §4.2); all lengths in mm unless named ``_m``.

    Parameters
    ----------
    seed : int, default 0
        Root of every random draw.
    grid_half_mm, grid_step_mm : float, default 20, 4
        Error positions on a square grid ``-half..+half`` in ``step`` (11 x 11 = 121).
    positions_mm : tuple of (x, y), optional
        Explicit error positions instead of the grid.
    repeats : int, default 1
        Episodes per position (each with its own randomisation).
    approach_height_mm : float, default 2
        Start height of the peg tip above the plate.
    descent_speed_mm_s : float, default 0.5
    force_target_n : float, default 30
        Tared ``Fz`` that ends the descent and is held.
    hold_ms : float, default 2000
    retract_speed_mm_s : float, default 5
    settle_ms : float, default 200
        Rest at the approach position before descending; the F/T sensor is tared on it.
    max_force_n : float, default 80
        Safety bound on the contact force: exceeding it stops the episode (SafetyError).
    force_time_constant_s : float, default 0.1
        Time constant of the admittance law that holds ``Fz`` during the hold.
    timestep : float, default 0.001
        Physics step [s], at most 1 ms.
    record_hz : float, default 500
        Control and recording rate; ``1 / (record_hz * timestep)`` must be an integer.
    peg_width_mm, peg_length_mm : float, default 10, 50
    clearance_mm : float, default 0.2
        Hole width minus peg width (0.1 mm per side).
    hole_depth_mm : float, default 3
    chamfer_mm : float, default 0.5
        45° chamfer on the hole's edge (0 for a sharp edge); must be < ``hole_depth_mm / 1.5``.
    edge_radius_mm : float, default 0.25
        Rounding of the peg's tip edge; the tip face is ``face_grid`` x ``face_grid``
        spheres of this radius (see :func:`_build_spec`).
    face_grid : int, default 5
        Contact spheres per side of the tip face (>= 2).
    hole_xyz_m : tuple of 3 float, default (0.55, 0.0, 0.20)
        Nominal top centre of the hole in the robot base frame [m].
    friction : (low, high), default (0.15, 0.35)
        Coulomb friction coefficient range.
    contact_timeconst : (low, high), default (0.01, 0.02)
        MuJoCo contact ``solref`` time constant range [s] (contact stiffness) of each
        contact. The tip face touches with ``face_grid**2`` contacts in parallel, and
        MuJoCo's contacts on one body add their stiffness, so the face as a whole responds
        ``face_grid`` times faster than one contact: at 0.002–0.004 s (0.4–0.8 ms for the
        face, under the 1 ms step) a peg pressed at 30 N and slid over the plate bounced in
        a period-3 limit cycle between 21 and 36 N, and lost contact for single steps
        (see ``tests/sim/test_peg_sliding.py``). At 0.01–0.02 s the sliding
        force stays within a few newtons of the set point and the tip sinks ~0.02 mm.
    hole_pos_std_mm, grasp_offset_std_mm : float, default 0.2, 0.2
        Per-axis std of the hole position error and the peg's offset in the gripper.
    center_radius_mm : float, default 2
        Errors this small are class ``center``.
    sensor_noise : bool, default True
        Pass the recordings through the sensor error models.
    cart_stiffness, cart_damping : tuple of 6 float
        Cartesian impedance at the TCP: (x, y, z) [N/m, N·s/m] and rotations
        [N·m/rad, N·m·s/rad]. KUKA's own Cartesian impedance mode allows up to 5000 N/m and
        300 N·m/rad; the default is stiffer (a position-controlled arm), which makes the
        force build up in ~2 s of the 0.5 mm/s descent instead of ~12 s.
    posture_kp, posture_kd : tuple of 7 float
        Weak joint servos that hold the posture (the arm's null space) [N·m/rad, N·m·s/rad].
        They act in joint space, not only in the null space, so they leak into the TCP
        wrench: at 50 N·m/rad the peg tilts enough under 30 N to bear on one edge
        (``My`` ~ -0.15 N·m everywhere); at 1 N·m/rad the leak is ~0.005 N·m.
    """

    seed: int = 0
    grid_half_mm: float = 20.0
    grid_step_mm: float = 4.0
    positions_mm: tuple[tuple[float, float], ...] | None = None
    repeats: int = 1
    approach_height_mm: float = 2.0
    descent_speed_mm_s: float = 0.5
    force_target_n: float = 30.0
    hold_ms: float = 2000.0
    retract_speed_mm_s: float = 5.0
    settle_ms: float = 200.0
    max_force_n: float = 80.0
    force_time_constant_s: float = 0.1
    timestep: float = 0.001
    record_hz: float = 500.0
    peg_width_mm: float = 10.0
    peg_length_mm: float = 50.0
    clearance_mm: float = 0.2
    hole_depth_mm: float = 3.0
    chamfer_mm: float = 0.5
    edge_radius_mm: float = 0.25
    face_grid: int = 5
    hole_xyz_m: tuple[float, float, float] = (0.55, 0.0, 0.20)
    friction: tuple[float, float] = (0.15, 0.35)
    contact_timeconst: tuple[float, float] = (0.01, 0.02)
    hole_pos_std_mm: float = 0.2
    grasp_offset_std_mm: float = 0.2
    center_radius_mm: float = 2.0
    sensor_noise: bool = True
    cart_stiffness: tuple[float, ...] = (20000.0, 20000.0, 20000.0, 600.0, 600.0, 600.0)
    cart_damping: tuple[float, ...] = (600.0, 600.0, 600.0, 6.0, 6.0, 6.0)
    posture_kp: tuple[float, ...] = (1.0,) * 7
    posture_kd: tuple[float, ...] = (1.0,) * 7

    def __post_init__(self) -> None:
        def positive(name: str, upper: float | None = None) -> None:
            v = getattr(self, name)
            if (
                isinstance(v, bool)
                or not isinstance(v, (int, float))
                or not math.isfinite(float(v) if abs(v) < 1e300 else math.inf)
            ):
                raise ConfigError(f"PegConfig.{name} must be a finite number, got {v!r}")
            if not v > 0 or (upper is not None and v > upper):
                rng = f"in (0, {upper}]" if upper is not None else "> 0"
                raise ConfigError(f"PegConfig.{name} must be {rng}, got {v!r}")
            setattr(self, name, float(v))

        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"PegConfig.seed must be an int >= 0, got {self.seed!r}")
        if isinstance(self.repeats, bool) or not isinstance(self.repeats, int) or self.repeats < 1:
            raise ConfigError(f"PegConfig.repeats must be an int >= 1, got {self.repeats!r}")
        for name in (
            "grid_half_mm",
            "grid_step_mm",
            "approach_height_mm",
            "descent_speed_mm_s",
            "force_target_n",
            "hold_ms",
            "retract_speed_mm_s",
            "settle_ms",
            "max_force_n",
            "force_time_constant_s",
            "record_hz",
            "peg_width_mm",
            "peg_length_mm",
            "hole_depth_mm",
            "center_radius_mm",
        ):
            positive(name)
        positive("timestep", 0.001)
        positive("clearance_mm", 1.0)
        for name in ("hole_pos_std_mm", "grasp_offset_std_mm"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not v >= 0:
                raise ConfigError(f"PegConfig.{name} must be >= 0, got {v!r}")
            setattr(self, name, float(v))
        if not isinstance(self.chamfer_mm, (int, float)) or not (
            0 <= self.chamfer_mm < self.hole_depth_mm / 1.5
        ):
            raise ConfigError(
                f"PegConfig.chamfer_mm must be in [0, hole_depth_mm / 1.5), got {self.chamfer_mm!r}"
            )
        self.chamfer_mm = float(self.chamfer_mm)
        if (
            isinstance(self.face_grid, bool)
            or not isinstance(self.face_grid, int)
            or not (2 <= self.face_grid <= 12)
        ):
            raise ConfigError(
                f"PegConfig.face_grid must be an int in [2, 12], got {self.face_grid!r}"
            )
        if not isinstance(self.edge_radius_mm, (int, float)) or not (
            0 < self.edge_radius_mm <= self.peg_width_mm / (2 * self.face_grid)
        ):
            raise ConfigError(
                "PegConfig.edge_radius_mm must be in (0, peg_width_mm / (2 * face_grid)], got "
                f"{self.edge_radius_mm!r}"
            )
        self.edge_radius_mm = float(self.edge_radius_mm)
        if self.max_force_n <= self.force_target_n:
            raise ConfigError(
                f"PegConfig.max_force_n ({self.max_force_n}) must exceed force_target_n "
                f"({self.force_target_n})"
            )
        sub = 1.0 / (self.record_hz * self.timestep)
        if abs(sub - round(sub)) > 1e-6 or round(sub) < 1:
            raise ConfigError(
                f"PegConfig: 1 / (record_hz * timestep) must be an integer >= 1, got {sub:g}"
            )
        self.friction = _pair(self.friction, "friction")
        self.contact_timeconst = _pair(self.contact_timeconst, "contact_timeconst")
        if self.friction[0] < 0:
            raise ConfigError(f"PegConfig.friction must be >= 0, got {self.friction}")
        if self.contact_timeconst[0] < 2 * self.timestep:
            raise ConfigError(
                "PegConfig.contact_timeconst must be >= 2 * timestep (MuJoCo's stability "
                f"limit), got {self.contact_timeconst} with timestep {self.timestep}"
            )
        try:
            self.hole_xyz_m = tuple(float(v) for v in self.hole_xyz_m)
        except (TypeError, ValueError):
            raise ConfigError(
                f"PegConfig.hole_xyz_m must be 3 numbers, got {self.hole_xyz_m!r}"
            ) from None
        if len(self.hole_xyz_m) != 3:
            raise ConfigError(f"PegConfig.hole_xyz_m must be 3 numbers, got {self.hole_xyz_m!r}")
        if not isinstance(self.sensor_noise, bool):
            raise ConfigError(
                f"PegConfig.sensor_noise must be true or false, got {self.sensor_noise!r}"
            )
        if self.positions_mm is not None:
            try:
                pos = tuple((float(x), float(y)) for x, y in self.positions_mm)
            except (TypeError, ValueError, OverflowError):
                raise ConfigError(
                    "PegConfig.positions_mm must be a list of (x, y) pairs in mm, got "
                    f"{self.positions_mm!r}"
                ) from None
            if not pos:
                raise ConfigError("PegConfig.positions_mm must not be empty")
            self.positions_mm = pos
        for name in ("posture_kp", "posture_kd"):
            try:
                v = tuple(float(x) for x in getattr(self, name))
            except (TypeError, ValueError, OverflowError):
                v = ()
            if len(v) != N_JOINTS or not all(math.isfinite(x) and x >= 0 for x in v):
                raise ConfigError(
                    f"PegConfig.{name} must be {N_JOINTS} numbers >= 0, got {getattr(self, name)!r}"
                )
            setattr(self, name, v)
        gains = ArmGains(kp=self.posture_kp, kd=self.posture_kd)
        self.posture_kp, self.posture_kd = gains.kp, gains.kd
        for name in ("cart_stiffness", "cart_damping"):
            try:
                v = tuple(float(x) for x in getattr(self, name))
            except (TypeError, ValueError):
                v = ()
            if len(v) != 6 or min(v) <= 0:
                raise ConfigError(
                    f"PegConfig.{name} must be 6 numbers > 0, got {getattr(self, name)!r}"
                )
            setattr(self, name, v)

    # ---- derived -----------------------------------------------------------------------
    @property
    def substeps(self) -> int:
        """Physics steps per control/recording tick."""
        return int(round(1.0 / (self.record_hz * self.timestep)))

    @property
    def hold_samples(self) -> int:
        """Length of the hold window in samples."""
        return int(round(self.hold_ms / 1000.0 * self.record_hz))

    def grid(self) -> np.ndarray:
        """Commanded error positions (P, 2) [mm]."""
        if self.positions_mm is not None:
            return np.asarray(self.positions_mm, dtype=float)
        n = int(round(self.grid_half_mm / self.grid_step_mm))
        ax = np.arange(-n, n + 1) * self.grid_step_mm
        gx, gy = np.meshgrid(ax, ax, indexing="xy")
        return np.stack([gx.ravel(), gy.ravel()], axis=1)

    def max_samples(self) -> int:
        """Upper bound on an episode's length in samples (the traces' padded length)."""
        travel = self.approach_height_mm + self.hole_depth_mm + _TRAVEL_BELOW_MM
        t = (
            self.settle_ms / 1000.0
            + travel / self.descent_speed_mm_s
            + self.hold_ms / 1000.0
            + (travel + 1.0) / self.retract_speed_mm_s
        )
        return int(np.ceil(t * self.record_hz)) + 2

    # ---- (de)serialisation -------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """A TOML-able dict (tuples as lists, ``None`` left out) with ``type = "peg"``."""
        out: dict[str, Any] = {"type": "peg"}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if v is None:
                continue
            if isinstance(v, tuple):
                v = [list(x) if isinstance(x, tuple) else x for x in v]
            out[f.name] = v
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PegConfig:
        """Inverse of :meth:`to_dict`; unknown keys are a :class:`ConfigError`."""
        d = dict(d)
        kind = d.pop("type", "peg")
        if kind != "peg":
            raise ConfigError(f"PegConfig: type must be 'peg', got {kind!r}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ConfigError(f"PegConfig: unknown field(s) {unknown}; known: {sorted(names)}")
        for k in (
            "friction",
            "contact_timeconst",
            "hole_xyz_m",
            "cart_stiffness",
            "cart_damping",
            "posture_kp",
            "posture_kd",
        ):
            if k in d and isinstance(d[k], list):
                d[k] = tuple(d[k])
        if isinstance(d.get("positions_mm"), list):  # TOML/JSON lists; __post_init__ checks
            d["positions_mm"] = tuple(
                tuple(p) if isinstance(p, list) else p for p in d["positions_mm"]
            )
        return cls(**d)

    @classmethod
    def quick(cls, **overrides: Any) -> PegConfig:
        """A small, fast protocol: 5 x 5 positions 10 mm apart, 2 mm/s, 500 ms hold."""
        kw: dict[str, Any] = dict(grid_step_mm=10.0, descent_speed_mm_s=2.0, hold_ms=500.0)
        kw.update(overrides)
        return cls(**kw)


def error_area(error_mm: np.ndarray, center_radius_mm: float = 2.0) -> np.ndarray:
    """Error-area class ids (see :data:`AREA_NAMES`) of errors (n, 2) [mm]."""
    e = np.atleast_2d(np.asarray(error_mm, dtype=float))
    ang = np.arctan2(e[:, 1], e[:, 0])
    sector = np.floor((ang + np.pi / 8) / (np.pi / 4)).astype(np.int64) % 8
    return np.where(np.hypot(e[:, 0], e[:, 1]) <= center_radius_mm, 8, sector)


# ---- scene ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Draw:
    friction: float
    timeconst: float
    hole_offset_m: tuple[float, float]
    grasp_offset_m: tuple[float, float]


def _build_spec(cfg: PegConfig, draw: _Draw | None, *, with_plate: bool) -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    spec.modelname = "peg_in_hole"
    spec.compiler.degree = False
    spec.option.timestep = cfg.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    flange = add_iiwa14(spec, gains=ArmGains(kp=cfg.posture_kp, kd=cfg.posture_kd))
    w = cfg.peg_width_mm / 2000.0
    length = cfg.peg_length_mm / 1000.0
    flange_z = IIWA14["flange_z"][0]
    # gravity compensation covers the tool too (the load data the real controller is given)
    grip = flange.add_body(name="gripper", pos=[0, 0, flange_z], gravcomp=1.0)
    grip.add_geom(
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.03, 0.04, GRIPPER_LENGTH / 2],
        pos=[0, 0, GRIPPER_LENGTH / 2],
        mass=GRIPPER_MASS,
        rgba=[0.3, 0.3, 0.35, 1],
        contype=0,
        conaffinity=0,
    )
    tip = GRIPPER_LENGTH - PEG_GRIP + length  # flange to peg tip along the tool axis
    # The F/T site (and TCP) is the nominal centre of the peg's tip face, its axes parallel
    # to the world's when the tool points down (a half turn about y from the flange frame).
    site_quat = [0.0, 0.0, 1.0, 0.0]
    grip.add_site(name="tcp", pos=[0, 0, tip], quat=site_quat, size=[0.002, 0, 0])
    gx, gy = draw.grasp_offset_m if draw is not None else (0.0, 0.0)
    # world-parallel grasp offset (gx, gy) is (-gx, gy) in the flange frame
    # The peg's body is a box that stops ``r`` short of the tip; its tip face is a grid of
    # spheres of radius ``r`` whose lowest points lie in the tip plane (a peg with its
    # bottom edge rounded by ``r``). A flat box face on the plate's box tops gets box-box
    # contacts that jump from step to step wherever a box edge lies under it (the seams
    # and the hole's edges), which shows as chatter in Mx, My; sphere contacts do not.
    r = cfg.edge_radius_mm / 1000.0
    peg = grip.add_geom(
        name="peg",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[w, w, (length - r) / 2],
        pos=[-gx, gy, tip - r - (length - r) / 2],
        density=STEEL_DENSITY,
        rgba=[0.75, 0.75, 0.8, 1],
    )
    geoms = [peg]
    ticks = np.linspace(-w + r, w - r, cfg.face_grid)
    for i, u in enumerate(ticks):
        for j, v in enumerate(ticks):
            geoms.append(
                grip.add_geom(
                    name=f"peg_face_{i}_{j}",
                    type=mujoco.mjtGeom.mjGEOM_SPHERE,
                    size=[r, 0, 0],
                    pos=[-gx + u, gy + v, tip - r],
                    mass=0.0,
                    rgba=[0.75, 0.75, 0.8, 1],
                )
            )
    for g in geoms:
        g.contype = 0
        g.conaffinity = 1 if with_plate else 0
        if draw is not None:
            g.friction = [draw.friction, 0.005, 0.0001]
            g.solref = [draw.timeconst, 1.0]
            g.solimp = [0.95, 0.99, 0.0005, 0.5, 2.0]
    spec.add_sensor(
        name="ft_force",
        type=mujoco.mjtSensor.mjSENS_FORCE,
        objtype=mujoco.mjtObj.mjOBJ_SITE,
        objname="tcp",
    )
    spec.add_sensor(
        name="ft_torque",
        type=mujoco.mjtSensor.mjSENS_TORQUE,
        objtype=mujoco.mjtObj.mjOBJ_SITE,
        objname="tcp",
    )
    # Cartesian impedance command frame: the nominal hole's top centre, world-parallel
    spec.worldbody.add_site(name="tcp_ref", pos=list(cfg.hole_xyz_m), size=[0.001, 0, 0])
    add_cartesian_impedance(
        spec,
        site="tcp",
        refsite="tcp_ref",
        stiffness=cfg.cart_stiffness,
        damping=cfg.cart_damping,
    )
    if with_plate:
        _add_plate(spec, cfg, draw)
    return spec


def _add_plate(spec: mujoco.MjSpec, cfg: PegConfig, draw: _Draw | None) -> None:
    """The plate with a blind, chamfered square hole, as boxes (all convex).

    Below the chamfer four walls bound the hole; above it the walls step back by the
    chamfer size ``c`` and four boxes turned 45° fill the step, their faces forming the
    chamfer; a floor box closes the hole. Where two chamfers meet at a corner their union
    is the surface.
    """
    hx, hy = draw.hole_offset_m if draw is not None else (0.0, 0.0)
    x0, y0, z0 = cfg.hole_xyz_m
    plate = spec.worldbody.add_body(name="plate", pos=[x0 + hx, y0 + hy, z0])
    s = (cfg.peg_width_mm + cfg.clearance_mm) / 2000.0  # hole half width
    c = cfg.chamfer_mm / 1000.0
    depth = cfg.hole_depth_mm / 1000.0
    reach = np.abs(cfg.grid()).max() / 1000.0 + cfg.peg_width_mm / 1000.0
    half = max(0.06, reach + 0.03)  # plate half size [m]
    base_t = 0.01
    boxes = []  # (name, centre, half sizes, quat)
    lo_h = (depth - c) / 2  # lower walls: z in [-depth, -c]
    lo_z = -(depth + c) / 2
    boxes += [
        ("wall_px", ((s + half) / 2, 0, lo_z), ((half - s) / 2, half, lo_h), None),
        ("wall_nx", (-(s + half) / 2, 0, lo_z), ((half - s) / 2, half, lo_h), None),
        ("wall_py", (0, (s + half) / 2, lo_z), (s, (half - s) / 2, lo_h), None),
        ("wall_ny", (0, -(s + half) / 2, lo_z), (s, (half - s) / 2, lo_h), None),
    ]
    if c > 0:
        sc = s + c
        up_h, up_z = c / 2, -c / 2  # upper walls: z in [-c, 0], stepped back by c
        boxes += [
            ("top_px", ((sc + half) / 2, 0, up_z), ((half - sc) / 2, half, up_h), None),
            ("top_nx", (-(sc + half) / 2, 0, up_z), ((half - sc) / 2, half, up_h), None),
            ("top_py", (0, (sc + half) / 2, up_z), (sc, (half - sc) / 2, up_h), None),
            ("top_ny", (0, -(sc + half) / 2, up_z), (sc, (half - sc) / 2, up_h), None),
        ]
        a, b = c / np.sqrt(2), c / (2 * np.sqrt(2))  # half length along / across the slope
        cz, sz = np.cos(np.pi / 8), np.sin(np.pi / 8)
        m = s + 0.75 * c
        zc = -0.75 * c
        boxes += [
            ("chamfer_px", (m, 0, zc), (a, sc, b), (cz, 0, -sz, 0)),
            ("chamfer_nx", (-m, 0, zc), (a, sc, b), (cz, 0, sz, 0)),
            ("chamfer_py", (0, m, zc), (sc, a, b), (cz, sz, 0, 0)),
            ("chamfer_ny", (0, -m, zc), (sc, a, b), (cz, -sz, 0, 0)),
        ]
    boxes.append(("floor", (0, 0, -depth - base_t / 2), (half, half, base_t / 2), None))
    for name, pos, size, quat in boxes:
        g = plate.add_geom(
            name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=list(size), pos=list(pos)
        )
        if quat is not None:
            g.quat = list(quat)
        g.rgba = [0.55, 0.6, 0.65, 1]
        g.contype = 1
        g.conaffinity = 0
        if draw is not None:
            g.friction = [draw.friction, 0.005, 0.0001]
            g.solref = [draw.timeconst, 1.0]
            g.solimp = [0.95, 0.99, 0.0005, 0.5, 2.0]


def _draw(cfg: PegConfig, index: int) -> tuple[_Draw, np.random.Generator]:
    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, index]))
    d = _Draw(
        friction=float(rng.uniform(*cfg.friction)),
        timeconst=float(rng.uniform(*cfg.contact_timeconst)),
        hole_offset_m=tuple(float(v) for v in rng.normal(0.0, cfg.hole_pos_std_mm, 2) / 1000),
        grasp_offset_m=tuple(float(v) for v in rng.normal(0.0, cfg.grasp_offset_std_mm, 2) / 1000),
    )
    return d, rng


_SESSION = 2**32 - 1  # SeedSequence key of the per-session draws


def _sensor_models(cfg: PegConfig) -> tuple[_sensors.SensorModel, _sensors.SensorModel]:
    """Joint-torque and wrist sensors of one recording session.

    A sensor's zero offset is set at power-up, not per episode: it is drawn once per
    session (``config.seed``) from the preset's ``bias_std`` and is then a constant bias of
    every episode, so the 121 positions of one run share it as on the real arm. Noise,
    drift and quantisation are drawn per episode.
    """
    rated = np.asarray(IIWA14["torque_limit"], dtype=float)
    jt = _sensors.joint_torque(
        range_min=tuple(-rated), range_max=tuple(rated), sample_rate=None, name="iiwa14_torque"
    )
    ft = _sensors.wrist_ft(sample_rate=None)
    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, _SESSION]))
    out = []
    for sensor in (jt, ft):
        n = len(sensor.channel_names)
        std = np.broadcast_to(np.asarray(sensor.bias_std, dtype=float), (n,))
        bias = np.broadcast_to(np.asarray(sensor.bias, dtype=float), (n,)) + rng.normal(0, std)
        out.append(sensor.replace(bias=tuple(bias.tolist()), bias_std=0.0))
    return out[0], out[1]


# ---- one episode ---------------------------------------------------------------------------


def _run(cfg: PegConfig, offset_mm: np.ndarray, index: int) -> dict[str, Any]:
    """Simulate one episode; returns true signals at the recording rate and the labels."""
    draw, rng = _draw(cfg, index)
    model = _build_spec(cfg, draw, with_plate=True).compile()
    data = mujoco.MjData(model)
    scratch = mujoco.MjData(model)
    tcp = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "tcp")
    peg = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "peg")
    plate = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "plate")
    adr_f = model.sensor_adr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, "ft_force")]
    adr_t = model.sensor_adr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, "ft_torque")]

    hole = np.asarray(cfg.hole_xyz_m)
    off = offset_mm / 1000.0
    z_app = cfg.approach_height_mm / 1000.0
    z_min = -(cfg.hole_depth_mm + _TRAVEL_BELOW_MM) / 1000.0
    start = np.array([hole[0] + off[0], hole[1] + off[1], hole[2] + z_app])
    q0 = solve_ik(model, scratch, tcp, start, TCP_ORIENTATION, Q_SEED)
    data.qpos[:N_JOINTS] = q0
    data.ctrl[:N_JOINTS] = q0  # posture servos hold the elbow where the IK put it
    cart = slice(N_JOINTS, N_JOINTS + 6)
    cmd = np.array([off[0], off[1], z_app, 0.0, 0.0, 0.0])
    data.ctrl[cart] = cmd
    mujoco.mj_forward(model, data)
    peg_xy = data.geom_xpos[peg][:2].copy()
    hole_xy = data.xpos[plate][:2].copy()
    error_mm = (peg_xy - hole_xy) * 1000.0

    dt = cfg.timestep * cfg.substeps
    n_settle = max(1, int(round(cfg.settle_ms / 1000.0 * cfg.record_hz)))
    n_hold = cfg.hold_samples
    L = cfg.max_samples()
    v_down = cfg.descent_speed_mm_s / 1000.0 * dt
    v_up = cfg.retract_speed_mm_s / 1000.0 * dt
    # admittance: the commanded height follows the force error with time constant tau on
    # the Cartesian z stiffness (the contact in series only makes the loop slower)
    adm = dt / (cfg.force_time_constant_s * cfg.cart_stiffness[2])

    # true signals, one row per tick
    t_arr = np.empty(L)
    qpos = np.empty((L, N_JOINTS))
    qvel = np.empty((L, N_JOINTS))
    qacc = np.empty((L, N_JOINTS))
    tau = np.empty((L, N_JOINTS))
    wrench = np.empty((L, 6))
    tcp_pos = np.empty((L, 3))
    tcp_mat = np.empty((L, 9))
    phase = np.empty(L, dtype=np.int8)
    sd = data.sensordata
    tare = np.zeros(6)
    z = z_app
    state, k_phase = 0, 0
    n = 0
    f_max = 0.0
    safety = ""
    sub_first = cfg.substeps - 1
    while n < L:
        fz = 0.0
        if n > 0:
            fz = tare[2] - wrench[n - 1, 2]
        if state == 0:  # settle
            if k_phase >= n_settle:
                tare = wrench[n - n_settle : n].mean(axis=0)
                state, k_phase = 1, 0
        if state == 1:  # descend
            if fz >= cfg.force_target_n or z <= z_min:
                state, k_phase = 2, 0
            else:
                z -= v_down
        if state == 2:  # hold the force
            if k_phase >= n_hold:
                state, k_phase = 3, 0
            else:
                z += min(max(adm * (fz - cfg.force_target_n), -v_down), v_down)
        if state == 3:  # retract
            if z >= z_app:
                break
            z = min(z + v_up, z_app)
        cmd[2] = z
        data.ctrl[cart] = cmd
        if sub_first:
            mujoco.mj_step(model, data, sub_first)
        qpos[n] = data.qpos[:N_JOINTS]
        qvel[n] = data.qvel[:N_JOINTS]
        mujoco.mj_step(model, data)
        # sensors, accelerations and site poses of the last step refer to its start state
        t_arr[n] = data.time - cfg.timestep
        qacc[n] = data.qacc[:N_JOINTS]
        tau[n] = sd[:N_JOINTS]
        wrench[n, :3] = sd[adr_f : adr_f + 3]
        wrench[n, 3:] = sd[adr_t : adr_t + 3]
        tcp_pos[n] = data.site_xpos[tcp]
        tcp_mat[n] = data.site_xmat[tcp]
        phase[n] = state
        if state > 0:
            fx, fy, fz_ = sd[adr_f] - tare[0], sd[adr_f + 1] - tare[1], sd[adr_f + 2] - tare[2]
            f = math.sqrt(fx * fx + fy * fy + fz_ * fz_)
            if f > f_max:
                f_max = f
            if f > cfg.max_force_n:
                safety = f"contact force {f:.1f} N exceeded max_force_n={cfg.max_force_n} N"
                n += 1
                break
        n += 1
        k_phase += 1
    if n >= L and not safety:
        safety = f"episode did not finish within {L} samples"
    sl = slice(0, n)
    return dict(
        t=t_arr[sl],
        qpos=qpos[sl],
        qvel=qvel[sl],
        qacc=qacc[sl],
        tau=tau[sl],
        # MuJoCo's force/torque sensor gives what the flange exerts on the gripper subtree
        # (+9.2 N up in free air); the environment's wrench on the tool is its opposite
        wrench=-wrench[sl],
        tcp_pos=tcp_pos[sl],
        tcp_mat=tcp_mat[sl],
        phase=phase[sl],
        n_settle=n_settle,
        error_mm=error_mm,
        draw=draw,
        rng=rng,
        f_max=f_max,
        safety=safety,
        inserted_depth_mm=float(-(tcp_pos[sl, 2].min() - hole[2]) * 1000.0),
    )


def _model_torques(cfg: PegConfig, qpos, qvel, qacc) -> np.ndarray:
    """Contact-free inverse dynamics (the robot's model: nominal grasp, no plate)."""
    model = _build_spec(cfg, None, with_plate=False).compile()
    model.opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_INVDISCRETE)
    data = mujoco.MjData(model)
    out = np.empty_like(qpos)
    for k in range(len(qpos)):
        data.qpos[:N_JOINTS] = qpos[k]
        data.qvel[:N_JOINTS] = qvel[k]
        data.qacc[:N_JOINTS] = qacc[k]
        mujoco.mj_inverse(model, data)
        out[k] = data.qfrc_inverse[:N_JOINTS]
    # the servo's gravity compensation is part of the measured torque, as is the
    # model's gravity term: both are in qfrc_inverse through qfrc_bias
    return out


def _rotvec(mats: np.ndarray) -> np.ndarray:
    """Rotation vectors (T, 3) of rotation matrices (T, 3, 3) or rows (T, 9)."""
    r = np.asarray(mats).reshape(-1, 3, 3)
    vee = np.stack([r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]], 1)
    cos = np.clip((np.trace(r, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos)
    sin = np.sin(theta)
    # theta / (2 sin theta) -> 1/2 as theta -> 0
    scale = np.where(sin > 1e-9, theta / (2.0 * np.where(sin > 1e-9, sin, 1.0)), 0.5)
    return vee * scale[:, None]


def peg_episode(params: dict[str, Any]):
    """One episode of the protocol as a one-sample trace Dataset (picklable for workers).

    Parameters
    ----------
    params : dict
        ``config`` (a :meth:`PegConfig.to_dict`), ``index`` (episode number, seeds the
        randomisation), ``position`` (grid index) and ``offset_mm`` (commanded error).
    """
    from assemblykit.data import Dataset

    cfg = PegConfig.from_dict(params["config"])
    index = int(params["index"])
    offset = np.asarray(params["offset_mm"], dtype=float)
    t0 = time.perf_counter()
    r = _run(cfg, offset, index)
    if r["safety"]:
        raise SafetyError(f"peg episode {index} (offset {offset.tolist()} mm): {r['safety']}")
    rng = r["rng"]
    jt, ft = _sensor_models(cfg)
    t = r["t"]
    tau_true = r["tau"]
    wrench_true = r["wrench"]
    if cfg.sensor_noise:
        tau_in = jt.apply(tau_true, t, rng)
        wrench_raw = ft.apply(wrench_true, t, rng)
    else:
        tau_in, wrench_raw = tau_true.copy(), wrench_true.copy()
    wrench_m, _ = _sensors.tare(wrench_raw, r["n_settle"])
    tau_ext = tau_in - _model_torques(cfg, r["qpos"], r["qvel"], r["qacc"])
    hole = np.asarray(cfg.hole_xyz_m)
    tcp_mm = (r["tcp_pos"] - hole) * 1000.0
    rot = _rotvec(r["tcp_mat"].reshape(-1, 3, 3) @ TCP_ORIENTATION.T)
    series = np.column_stack(
        [tau_ext, tau_in, wrench_m, tcp_mm, rot, r["qpos"], r["phase"].astype(float)]
    )
    n = len(series)
    L = cfg.max_samples()
    padded = np.empty((L, series.shape[1]))
    padded[:n] = series
    padded[n:] = series[-1]
    wall = time.perf_counter() - t0
    err = r["error_mm"]
    y = int(error_area(err, cfg.center_radius_mm)[0])
    d = r["draw"]
    meta = {
        "episode": index,
        "offset_mm": offset.tolist(),
        "friction": d.friction,
        "contact_timeconst": d.timeconst,
        "hole_offset_mm": (np.asarray(d.hole_offset_m) * 1000).tolist(),
        "grasp_offset_mm": (np.asarray(d.grasp_offset_m) * 1000).tolist(),
        "sim_seconds": float(n / cfg.record_hz),
        "wall_seconds": wall,
        "max_force_n": r["f_max"],
        "inserted_depth_mm": r["inserted_depth_mm"],
    }
    return Dataset(
        X=padded.T[None].astype(np.float32),
        y=np.array([y]),
        class_names=AREA_NAMES,
        targets=err[None].astype(np.float32),
        target_names=("error_x", "error_y"),
        target_units=("mm", "mm"),
        groups=np.array([int(params["position"])]),
        lengths=np.array([n]),
        channel_names=TRACE_CHANNELS,
        channel_units=TRACE_UNITS,
        sample_rate=cfg.record_hz,
        meta={"episodes": [meta]},
    )


# ---- the protocol --------------------------------------------------------------------------


def traces_path(out: str | Path) -> Path:
    """Where :func:`simulate_peg` writes the whole-episode traces next to ``out``."""
    out = Path(out)
    return out.with_name(f"{out.stem}_traces{out.suffix or '.h5'}")


def _episode_params(cfg: PegConfig) -> tuple[list[dict[str, Any]], list[str]]:
    grid = cfg.grid()
    cd = cfg.to_dict()
    params, keys = [], []
    for rep in range(cfg.repeats):
        for p, off in enumerate(grid):
            i = rep * len(grid) + p
            params.append({"config": cd, "index": i, "position": p, "offset_mm": off.tolist()})
            keys.append(f"seed{cfg.seed}-ep{i:05d}")
    return params, keys


def _template(cfg: PegConfig):
    from assemblykit.data import Dataset

    return Dataset(
        X=np.zeros((0, len(TRACE_CHANNELS), cfg.max_samples()), np.float32),
        y=np.zeros(0, np.int64),
        class_names=AREA_NAMES,
        targets=np.zeros((0, 2), np.float32),
        target_names=("error_x", "error_y"),
        target_units=("mm", "mm"),
        groups=np.zeros(0, np.int64),
        lengths=np.ones(0, np.int64),
        channel_names=TRACE_CHANNELS,
        channel_units=TRACE_UNITS,
        sample_rate=cfg.record_hz,
        meta=_meta(cfg),
    )


def _meta(cfg: PegConfig) -> dict[str, Any]:
    return {
        "task": "peg-in-hole",
        "seed_paper": "001",
        "scene": "peg",
        "config": cfg.to_dict(),
        "phases": list(PHASES),
        "eq1_channels": list(EQ1_CHANNELS),
        "wrench_frame": "TCP (peg tip centre), world-parallel axes, wrench on the tool",
        "tau_ext": "tau_in - inverse dynamics of the contact-free model",
        "classes": "45-degree sectors of the error direction; center if |e| <= center_radius_mm",
    }


def hold_windows(traces) -> Any:
    """Cut the hold window (Eq. 1 channels) out of a trace Dataset: (n, 20, hold samples)."""
    from assemblykit.data import Dataset

    cfg = PegConfig.from_dict(traces.meta["config"])
    n_hold = cfg.hold_samples
    ph = traces.X[:, TRACE_CHANNELS.index("phase")]
    X = np.empty((len(traces), len(EQ1_CHANNELS), n_hold), np.float32)
    for i in range(len(traces)):
        start = int(np.flatnonzero(ph[i] == 2)[0])
        X[i] = traces.X[i, : len(EQ1_CHANNELS), start : start + n_hold]
    meta = dict(traces.meta)
    meta["sample"] = f"hold window: {cfg.hold_ms:g} ms of steady press at {cfg.force_target_n:g} N"
    return Dataset(
        X=X,
        y=traces.y,
        class_names=traces.class_names,
        targets=traces.targets,
        target_names=traces.target_names,
        target_units=traces.target_units,
        groups=traces.groups,
        channel_names=EQ1_CHANNELS,
        channel_units=EQ1_UNITS,
        sample_rate=traces.sample_rate,
        meta=meta,
    )


@SCENES.register("peg", seed=1, kind="peg-in-hole")
def simulate_peg(
    config: PegConfig | None = None,
    out: str | Path | None = None,
    *,
    workers: int = 1,
    ray_address: str | None = None,
    progress: bool = True,
    verbose: bool = True,
):
    """Run the peg-in-hole protocol of seed 001 §4.2 and return the hold-window Dataset.

    Parameters
    ----------
    config : PegConfig, optional
        Protocol and randomisation (default :class:`PegConfig`: 121 positions).
    out : path, optional
        HDF5 file for the hold-window dataset; the whole-episode traces go to
        :func:`traces_path` ``(out)`` and are resumable (finished episodes are kept when a
        run is interrupted and skipped when it is repeated). Without ``out`` nothing is
        written.
    workers : int, default 1
        Processes.
    ray_address : str, optional
        Ray cluster to run the episodes on.
    progress : bool, default True
        Show a progress bar.
    verbose : bool, default True
        Print the simulated seconds per wall-clock second.

    Returns
    -------
    Dataset
        ``(n, 20, hold samples)``; ``meta["sim_seconds"]``, ``meta["wall_seconds"]`` and
        ``meta["realtime_factor"]`` (simulated seconds per wall-clock second of this run).
    """
    from assemblykit.data import Dataset, load_dataset
    from assemblykit.sim.record import run_episodes

    cfg = config if config is not None else PegConfig()
    if not isinstance(cfg, PegConfig):
        raise ConfigError(f"simulate_peg: config must be a PegConfig, got {type(cfg).__name__}")
    params, keys = _episode_params(cfg)
    t0 = time.perf_counter()
    tpath = traces_path(out) if out is not None else None
    results = run_episodes(
        peg_episode,
        params,
        out=tpath,
        template=_template(cfg) if tpath is not None else None,
        keys=keys,
        workers=workers,
        ray_address=ray_address,
        progress=progress,
        description="peg-in-hole",
    )
    wall = time.perf_counter() - t0
    if tpath is not None:
        traces = load_dataset(tpath)
    else:
        traces = Dataset.concat(results)
        traces.meta = _meta(cfg)
    if len(traces) != len(params):
        raise ConfigError(
            f"{tpath}: holds {len(traces)} episodes, the config asks for {len(params)}; "
            "it was written with another config; delete it to start again"
        )
    # simulated time of the episodes computed in this call (a resumed run skips some)
    sim = float(sum(r.lengths[0] for r in results if r is not None) / cfg.record_hz)
    ds = hold_windows(traces)
    ds.meta["episodes"] = _episode_meta(traces, cfg)
    ds.meta.update(
        sim_seconds=sim,
        wall_seconds=wall,
        realtime_factor=sim / wall if wall > 0 else float("inf"),
        workers=workers,
        traces=str(tpath) if tpath is not None else None,
    )
    if out is not None:
        ds.save(out)
    if verbose:
        print(
            f"peg: {len(ds)} episodes, {sim:.1f} simulated s in {wall:.1f} wall s = "
            f"{ds.meta['realtime_factor']:.1f} sim-s per wall-s ({workers} worker(s))"
        )
    return ds


def _episode_meta(traces, cfg: PegConfig) -> list[dict[str, Any]]:
    """Per-episode facts: the draws (recomputed from the seed) and what the traces show.

    Rows of a trace file are in episode order (the recorder appends in order, also when it
    resumes), so row ``i`` is episode ``i``.
    """
    out = []
    grid = cfg.grid()
    iz, ifz = TRACE_CHANNELS.index("tcp_z"), TRACE_CHANNELS.index("Fz")
    for i in range(len(traces)):
        d, _ = _draw(cfg, i)
        n = int(traces.lengths[i])
        out.append(
            {
                "episode": i,
                "position": int(traces.groups[i]),
                "offset_mm": grid[i % len(grid)].tolist(),
                "friction": d.friction,
                "contact_timeconst": d.timeconst,
                "hole_offset_mm": [v * 1000.0 for v in d.hole_offset_m],
                "grasp_offset_mm": [v * 1000.0 for v in d.grasp_offset_m],
                "sim_seconds": n / cfg.record_hz,
                "max_fz_n": float(traces.X[i, ifz, :n].max()),
                "inserted_depth_mm": float(-traces.X[i, iz, :n].min()),
            }
        )
    return out


# ---- figure --------------------------------------------------------------------------------

# panel (row, col) of each class in a 3 x 3 figure laid out like the error directions
_PANEL = {"NW": (0, 0), "N": (0, 1), "NE": (0, 2), "W": (1, 0), "center": (1, 1), "E": (1, 2)}
_PANEL.update({"SW": (2, 0), "S": (2, 1), "SE": (2, 2)})


def plot_peg_traces(traces, path: str | Path, *, before_s: float = 1.0) -> Path:
    """PNG of F/T traces per error area, aligned at the start of the hold.

    Each of the 3 x 3 panels sits where its error direction points (``center`` in the
    middle) and shows every episode of that class: ``Fz`` on the left axis, ``Mx`` and
    ``My`` on the right.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    ch = {name: TRACE_CHANNELS.index(name) for name in ("Fz", "Mx", "My", "phase")}
    rate = traces.sample_rate or 500.0
    fig, axes = plt.subplots(3, 3, figsize=(13, 10), sharex=True, sharey=True)
    twins = {}
    for name, (r, c) in _PANEL.items():
        ax = axes[r, c]
        tw = ax.twinx()
        twins[name] = tw
        k = AREA_NAMES.index(name)
        idx = np.flatnonzero(traces.y == k)
        ax.set_title(f"{name} (n={len(idx)})")
        for i in idx:
            ln = int(traces.lengths[i]) if traces.lengths is not None else traces.length
            x = traces.X[i, :, :ln]
            start = int(np.flatnonzero(x[ch["phase"]] == 2)[0])
            t = (np.arange(ln) - start) / rate
            keep = t >= -before_s
            ax.plot(t[keep], x[ch["Fz"], keep], color="tab:blue", lw=0.6, alpha=0.6)
            tw.plot(t[keep], x[ch["Mx"], keep], color="tab:red", lw=0.6, alpha=0.6)
            tw.plot(t[keep], x[ch["My"], keep], color="tab:green", lw=0.6, alpha=0.6)
        if c == 0:
            ax.set_ylabel("Fz [N] (blue)")
        if c == 2:
            tw.set_ylabel("Mx red, My green [N·m]")
        if r == 2:
            ax.set_xlabel("time from hold start [s]")
    lim = max(max(abs(v) for v in tw.get_ylim()) for tw in twins.values())
    for tw in twins.values():
        tw.set_ylim(-lim, lim)
    fig.suptitle("peg-in-hole: TCP force/torque per error area (seed 001 §4.2 protocol)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

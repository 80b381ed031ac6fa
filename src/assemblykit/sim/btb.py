"""Board-to-board (BtB) connector mating twin (seed 000) and its data-collection protocol.

Scene (built in code with ``mujoco.MjSpec``, SI units: metres, kilograms, seconds)
-------------------------------------------------------------------------------------
- **Receptacle** (female, fixed on the PCB, top of the PCB at z = 0): a floor (the seat, at
  z = 0.1 mm), four outer walls up to z = 0.6 mm around a cavity 0.01 mm (``clearance_mm``)
  wider per side than the plug, 45° lead-in chamfers on the walls' top inner edges (rotated
  boxes, ``chamfer_x_mm`` on the end walls, ``chamfer_y_mm`` on the long walls), a centre
  island, and two contact-beam rows (one body per row on a Y slide joint with a preloaded
  spring, ``contact_stiffness_n_per_mm``) whose capsule tips stand 0.05 mm into the path of
  the plug's pins.
- **Plug** (male, 11 mm x 2 mm, 0.7 mm high, so the mated stack height is 0.8 mm): two
  long walls carrying 2 x 25 pin capsules at 0.4 mm pitch on their inner faces, end walls,
  a top plate, rounded bottom edges (capsules). It hangs from the end-effector on two
  slide joints X, Y with springs and damping: the flexible film (plus suction-cup) planar
  compliance, ``film_stiffness_n_per_mm``.
- **End-effector** (suction cup on the robot flange): a body on a Z slide joint driven by a
  position actuator whose gain is the arm + sensor stiffness ``robot_stiffness_n_per_mm``
  (a mocap body would teleport and leave friction blind to its motion). The 6-axis force
  sensor is a site on the plug top: MuJoCo ``force`` / ``torque`` sensors give the wrench
  between the EE and the plug, passed through the DynPick sensor model (1 kHz, 14-bit).
  Sign: the reported wrench is what the plug exerts on the sensor, so pressing the plug
  onto the receptacle reads **Fz > 0**.

Numerics: a 20 µs step (``timestep_s``) with implicit-fast integration and elliptic
friction cones; contact ``solref`` time constant 0.2 ms (``contact_timeconst_s``; 20-40 µs
gave bouncing contacts and force spikes up to 50 N at this mass scale), ``solimp`` width 1 µm
(MuJoCo's 1 mm default is bigger than the geometry), solver tolerance 1e-10. Checked:
contact penetration stays below 1 µm, and at a fixed contact time constant the pin peak,
lead-in and plateau forces agree within 0.1 % (aligned) and 1.5 % (0.08, 0.10 mm offset)
between 10 µs and 20 µs steps.

Collection protocol (seed 000 §3.5)
-----------------------------------
- G is the aligned point; the tolerance area is the rectangle ``tolerance_x_mm`` x
  ``tolerance_y_mm`` (0.18 x 0.23 mm) *centred on G*. Commanded offsets lie on a
  ``grid_step_mm`` (0.02 mm) grid inside it: 9 x 11 = 99 points.
- Each point is pushed ``repetitions`` times; the actual offset adds the robot's
  repeatability, uniform in ±``repeatability_mm`` (0.02 mm) per axis.
- **Region classes** (Fig. 11/14, from the prose: four areas by distance from G):
  normalised elliptic distance ``r = sqrt((dx / 0.09)^2 + (dy / 0.115)^2)`` of the
  *commanded* point; ``class1`` r < 0.45, ``class2`` < 0.70, ``class3`` < 0.95, ``class4``
  beyond (17/26/28/28 of the 99 points). Labels use the commanded point, as the seed's do;
  the repeatability noise is what makes classes overlap.
- **Outside points** (failures): with ``outside_repetitions`` > 0, eight points at 1.5x the
  half-tolerance (±0.135 mm in X, ±0.1725 mm in Y and the four diagonals) beyond the
  lead-in's capture range; they get the fifth class ``outside``. What physically happened is
  in the targets: ``mated`` (1 when the plug reached the seat) and ``peak_force`` [N].
- **One push**: tare for ``tare_s`` at rest (sensor averaged), then move down at
  ``speed_mm_s`` from ``approach_mm`` above the receptacle; stop (hold the position) when the
  tared Fz reaches ``target_force_n`` or would exceed ``force_limit_n``, the controller
  reading the sensor at its 1 kHz rate.
- **Series**: 50 (``series_length``) samples of tared Fz at equal times over the nominal
  push duration ``(approach + insertion depth + target / robot stiffness + 0.02 mm) / speed``
  from motion start (sample k at the (k+1)/50 point); after a stop the EE holds still and
  the sensor keeps reading the held force.
- **Domain randomisation** per push (seeded): friction uniform in ``friction``; contact
  stiffness: the beam springs scale by ``1 + U(-s, s)`` (``contact_stiffness_spread``) and
  a softer draw also lengthens the contact time constant by ``1 / sqrt(scale)`` (a stiffer
  one keeps it, for stability); film stiffness scales by ``1 + U(-s, s)``
  (``film_stiffness_spread``).

Every push is seeded from ``(seed, point index, repetition)``, so results do not depend on
the order, the process or the machine that simulates them.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from assemblykit.errors import ConfigError
from assemblykit.registry import SCENES

__all__ = [
    "CLASS_NAMES",
    "BtbConfig",
    "BtbPush",
    "BtbTwin",
    "btb_series",
    "btb_stop_rule",
    "build_btb_spec",
    "collection_points",
    "episode_params",
    "push_once",
    "region_class",
    "simulate_btb",
    "write_dynpick_stream",
]

MM = 1e-3
CLASS_NAMES = ("class1", "class2", "class3", "class4")
OUTSIDE_CLASS = "outside"
TARGET_NAMES = ("dx_cmd", "dy_cmd", "dx", "dy", "mated", "peak_force")
TARGET_UNITS = ("mm", "mm", "mm", "mm", "", "N")

# Fixed geometry [mm] (Table 2 / Fig. 4 of seed 000: 0.4 mm pitch, 2 x 25 pins, 0.8 mm mated).
PITCH = 0.4
PINS_PER_ROW = 25
PLUG_HALF = (5.5, 1.0, 0.35)  # plug housing half sizes x, y, z
PLUG_WALL = 0.3  # plug long-wall thickness (y)
SEAT_Z = 0.1  # receptacle floor top = plug bottom when mated
WALL_TOP_Z = 0.6  # receptacle wall top; insertion depth 0.5 mm
WALL_T = 0.3
PIN_R = 0.05
TIP_R = 0.05
INTERFERENCE = 0.05  # beam tips reach this far into the pins' path
BEAM_PRELOAD = 0.02  # spring pre-compression at the beam's stop [mm]
EDGE_R = 0.03  # rounded plug bottom edges
PLUG_MASS = 2e-3  # kg, plug + suction-cup tip below the sensor
EE_MASS = 0.05  # kg, moving flange mass in the servo loop
BEAM_MASS = 5e-4


def _pair(v: Any, name: str) -> tuple[float, float]:
    try:
        a, b = (float(x) for x in v)
    except (TypeError, ValueError):
        raise ConfigError(f"BtbConfig.{name} must be two numbers, got {v!r}") from None
    return a, b


@dataclass
class BtbConfig:
    """Settings of a BtB data collection (units in the field names).

    Use :meth:`quick` for a small run, :meth:`to_dict` / :meth:`from_dict` for TOML.
    """

    seed: int = 0
    grid_step_mm: float = 0.02
    tolerance_x_mm: float = 0.18
    tolerance_y_mm: float = 0.23
    repetitions: int = 10
    repeatability_mm: float = 0.02
    outside_repetitions: int = 3
    class_edges: tuple[float, float, float] = (0.45, 0.70, 0.95)
    series_length: int = 50
    speed_mm_s: float = 5.0
    approach_mm: float = 0.05
    tare_s: float = 0.02
    target_force_n: float = 30.0
    force_limit_n: float = 40.0
    clearance_mm: float = 0.01
    chamfer_x_mm: float = 0.10
    chamfer_y_mm: float = 0.13
    friction: tuple[float, float] = (0.25, 0.35)
    film_stiffness_n_per_mm: tuple[float, float] = (20.0, 15.0)
    film_damping_ratio: float = 0.5
    film_stiffness_spread: float = 0.15
    contact_stiffness_n_per_mm: float = 100.0
    contact_stiffness_spread: float = 0.10
    robot_stiffness_n_per_mm: float = 1000.0
    timestep_s: float = 2e-5
    contact_timeconst_s: float = 2e-4
    sensor_rate_hz: float = 1000.0
    type: str = field(default="btb", init=False)

    def __post_init__(self) -> None:
        self.class_edges = tuple(float(e) for e in self.class_edges)
        self.friction = _pair(self.friction, "friction")
        self.film_stiffness_n_per_mm = _pair(
            self.film_stiffness_n_per_mm, "film_stiffness_n_per_mm"
        )
        ints = ("seed", "repetitions", "outside_repetitions", "series_length")
        for name in ints:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer):
                raise ConfigError(f"BtbConfig.{name} must be an int, got {v!r}")
        positive = (
            "grid_step_mm",
            "tolerance_x_mm",
            "tolerance_y_mm",
            "speed_mm_s",
            "tare_s",
            "target_force_n",
            "force_limit_n",
            "clearance_mm",
            "chamfer_x_mm",
            "chamfer_y_mm",
            "contact_stiffness_n_per_mm",
            "robot_stiffness_n_per_mm",
            "timestep_s",
            "contact_timeconst_s",
            "sensor_rate_hz",
            "film_damping_ratio",
        )
        for name in positive:
            v = getattr(self, name)
            if not isinstance(v, int | float) or isinstance(v, bool) or not v > 0:
                raise ConfigError(f"BtbConfig.{name} must be a number > 0, got {v!r}")
            setattr(self, name, float(v))
        for name in (
            "repeatability_mm",
            "approach_mm",
            "film_stiffness_spread",
            "contact_stiffness_spread",
        ):
            v = getattr(self, name)
            if not isinstance(v, int | float) or not v >= 0:
                raise ConfigError(f"BtbConfig.{name} must be a number >= 0, got {v!r}")
            setattr(self, name, float(v))
        if self.seed < 0:
            raise ConfigError(f"BtbConfig.seed must be >= 0, got {self.seed}")
        if self.repetitions < 1 or self.series_length < 2 or self.outside_repetitions < 0:
            raise ConfigError(
                "BtbConfig: repetitions >= 1, series_length >= 2, outside_repetitions >= 0"
            )
        if len(self.class_edges) != len(CLASS_NAMES) - 1 or list(self.class_edges) != sorted(
            self.class_edges
        ):
            raise ConfigError(
                f"BtbConfig.class_edges must be 3 increasing radii, got {self.class_edges}"
            )
        if not 0 <= self.friction[0] <= self.friction[1]:
            raise ConfigError(
                f"BtbConfig.friction must be a range 0 <= lo <= hi, got {self.friction}"
            )
        if min(self.film_stiffness_n_per_mm) <= 0:
            raise ConfigError("BtbConfig.film_stiffness_n_per_mm must be > 0 in X and Y")
        if max(self.film_stiffness_spread, self.contact_stiffness_spread) >= 1:
            raise ConfigError("BtbConfig: stiffness spreads must be < 1 (relative)")
        if self.target_force_n >= self.force_limit_n:
            raise ConfigError(
                f"BtbConfig.target_force_n ({self.target_force_n}) must be below force_limit_n "
                f"({self.force_limit_n})"
            )
        if self.contact_timeconst_s < 2 * self.timestep_s:
            raise ConfigError(
                f"BtbConfig.contact_timeconst_s ({self.contact_timeconst_s}) must be at least two "
                f"timesteps ({2 * self.timestep_s}) for MuJoCo's soft contacts to be stable"
            )
        if 1.0 / self.sensor_rate_hz < self.timestep_s:
            raise ConfigError("BtbConfig.sensor_rate_hz must not exceed the simulation rate")

    @classmethod
    def quick(cls, **overrides: Any) -> BtbConfig:
        """A small run (~30 pushes, seconds): 0.04 mm grid, one push per point."""
        kw: dict[str, Any] = dict(grid_step_mm=0.04, repetitions=1, outside_repetitions=1)
        kw.update(overrides)
        return cls(**kw)

    def to_dict(self) -> dict[str, Any]:
        """TOML-ready dict (with a ``type`` field)."""
        d = dataclasses.asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> BtbConfig:
        """Inverse of :meth:`to_dict`; unknown keys are an error."""
        d = dict(d)
        kind = d.pop("type", "btb")
        if kind != "btb":
            raise ConfigError(f"config type is {kind!r}, expected 'btb'")
        names = {f.name for f in dataclasses.fields(cls) if f.init}
        unknown = set(d) - names
        if unknown:
            raise ConfigError(f"unknown BtbConfig keys {sorted(unknown)}; known: {sorted(names)}")
        return cls(**d)

    # derived quantities
    @property
    def push_duration_s(self) -> float:
        """Nominal push duration over which the series is sampled [s]."""
        travel = (
            self.approach_mm
            + (WALL_TOP_Z - SEAT_Z)
            + self.target_force_n / self.robot_stiffness_n_per_mm
            + 0.02
        )
        return travel / self.speed_mm_s

    @property
    def episode_duration_s(self) -> float:
        return self.tare_s + self.push_duration_s


def region_class(dx_mm: Any, dy_mm: Any, config: BtbConfig) -> np.ndarray:
    """Region class ids (0..3) of offsets from G by normalised elliptic distance; 4 = outside."""
    hx, hy = config.tolerance_x_mm / 2, config.tolerance_y_mm / 2
    dx, dy = np.asarray(dx_mm, dtype=float), np.asarray(dy_mm, dtype=float)
    r = np.sqrt((dx / hx) ** 2 + (dy / hy) ** 2)
    cls = np.digitize(r, config.class_edges)
    inside = (np.abs(dx) <= hx + 1e-9) & (np.abs(dy) <= hy + 1e-9)
    return np.where(inside, cls, len(CLASS_NAMES)).astype(np.int64)


def collection_points(config: BtbConfig) -> list[dict[str, Any]]:
    """Commanded points: the grid over the tolerance area, then the outside points."""
    hx, hy = config.tolerance_x_mm / 2, config.tolerance_y_mm / 2
    s = config.grid_step_mm
    kx = np.arange(-math.floor(hx / s + 1e-9), math.floor(hx / s + 1e-9) + 1)
    ky = np.arange(-math.floor(hy / s + 1e-9), math.floor(hy / s + 1e-9) + 1)
    pts = [
        (float(round(i * s, 9)), float(round(j * s, 9)), config.repetitions) for i in kx for j in ky
    ]
    if config.outside_repetitions:
        for ux, uy in ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)):
            pts.append((1.5 * hx * ux, 1.5 * hy * uy, config.outside_repetitions))
    return [{"index": i, "dx": dx, "dy": dy, "repetitions": n} for i, (dx, dy, n) in enumerate(pts)]


# ---- scene -----------------------------------------------------------------------------------


def build_btb_spec(
    config: BtbConfig,
    *,
    offset_mm: tuple[float, float] = (0.0, 0.0),
    friction: float | None = None,
    contact_scale: float = 1.0,
    film_scale: float = 1.0,
):
    """The MjSpec of one push: receptacle, plug at ``offset_mm`` from G, EE servo, sensor.

    ``friction``, ``contact_scale`` and ``film_scale`` are the domain-randomised values
    (default: nominal).
    """
    import mujoco

    mu = float(np.mean(config.friction)) if friction is None else float(friction)
    dt = config.timestep_s
    spec = mujoco.MjSpec()
    spec.modelname = "btb"
    opt = spec.option
    opt.timestep = dt
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    opt.impratio = 1.0
    opt.tolerance = 1e-10
    opt.ccd_tolerance = 1e-10
    opt.iterations = 50
    # Softer contacts when the contact stiffness is scaled down: time constant ~ 1/sqrt(k).
    tc = config.contact_timeconst_s / math.sqrt(min(contact_scale, 1.0))
    solref = [tc, 1.0]
    solimp = [0.95, 0.99, 1e-6, 0.5, 2.0]

    def geom(body, name, kind, group, **kw):
        g = body.add_geom()
        g.name = name
        g.type = kind
        for k, v in kw.items():
            setattr(g, k, v)
        g.contype, g.conaffinity = (1, 2) if group == "plug" else (2, 1)
        g.friction = [mu, 0.005, 0.0001]
        g.solref = solref
        g.solimp = solimp
        g.rgba = [0.85, 0.75, 0.3, 1] if group == "plug" else [0.2, 0.2, 0.25, 1]
        return g

    BOX, CAP = mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_CAPSULE

    def box(body, name, half, pos, group, quat=None):
        kw = dict(size=[h * MM for h in half], pos=[p * MM for p in pos])
        if quat is not None:
            kw["quat"] = quat
        return geom(body, name, BOX, group, **kw)

    def capsule(body, name, r, a, b, group):
        return geom(body, name, CAP, group, size=[r * MM, 0, 0], fromto=[v * MM for v in (*a, *b)])

    rec = spec.worldbody.add_body()
    rec.name = "receptacle"
    px, py, pz = PLUG_HALF
    ax, ay = px + config.clearance_mm, py + config.clearance_mm
    box(rec, "seat", [px + 1.0, py + 0.6, SEAT_Z / 2], [0, 0, SEAT_Z / 2], "rec")
    th = 0.02  # chamfer box half thickness
    for axis, (a_in, a_len, ch) in (
        ("x", (ax, ay, config.chamfer_x_mm)),
        ("y", (ay, ax, config.chamfer_y_mm)),
    ):
        lo_h = (WALL_TOP_Z - ch - SEAT_Z) / 2
        for sgn in (-1, 1):
            lo_c, hi_c = a_in + WALL_T / 2, a_in + ch + (WALL_T - ch) / 2
            # the slope face runs from (a_in, top - ch) to (a_in + ch, top); the box sits behind it
            n = np.array([-sgn, 1.0]) / math.sqrt(2)
            c = np.array([sgn * (a_in + ch / 2), WALL_TOP_Z - ch / 2]) - n * th
            half_slope = ch * math.sqrt(2) / 2
            if axis == "x":
                box(
                    rec,
                    f"wall_x{sgn:+d}_lo",
                    [WALL_T / 2, a_len + WALL_T, lo_h],
                    [sgn * lo_c, 0, SEAT_Z + lo_h],
                    "rec",
                )
                box(
                    rec,
                    f"wall_x{sgn:+d}_hi",
                    [(WALL_T - ch) / 2, a_len + WALL_T, ch / 2],
                    [sgn * hi_c, 0, WALL_TOP_Z - ch / 2],
                    "rec",
                )
                ang = -sgn * math.pi / 4
                q = [math.cos(ang / 2), 0, math.sin(ang / 2), 0]
                box(
                    rec,
                    f"chamfer_x{sgn:+d}",
                    [half_slope, a_len, th],
                    [c[0], 0, c[1]],
                    "rec",
                    quat=q,
                )
            else:
                box(
                    rec,
                    f"wall_y{sgn:+d}_lo",
                    [a_len, WALL_T / 2, lo_h],
                    [0, sgn * lo_c, SEAT_Z + lo_h],
                    "rec",
                )
                box(
                    rec,
                    f"wall_y{sgn:+d}_hi",
                    [a_len, (WALL_T - ch) / 2, ch / 2],
                    [0, sgn * hi_c, WALL_TOP_Z - ch / 2],
                    "rec",
                )
                ang = sgn * math.pi / 4
                q = [math.cos(ang / 2), math.sin(ang / 2), 0, 0]
                box(
                    rec,
                    f"chamfer_y{sgn:+d}",
                    [a_len, half_slope, th],
                    [0, c[0], c[1]],
                    "rec",
                    quat=q,
                )
    pin_x = (np.arange(PINS_PER_ROW) - (PINS_PER_ROW - 1) / 2) * PITCH
    row_half = pin_x[-1] + PIN_R  # 4.85 mm
    box(rec, "island", [row_half + 0.05, 0.35, 0.2], [0, 0, 0.3], "rec")
    pin_face = py - PLUG_WALL - PIN_R  # pins' inner surface |y| = 0.65 mm
    kb = config.contact_stiffness_n_per_mm * contact_scale / MM
    for sgn in (-1, 1):
        beam = rec.add_body()
        beam.name = f"beam{sgn:+d}"
        beam.mass, beam.inertia, beam.explicitinertial = BEAM_MASS, [1e-10] * 3, True
        j = beam.add_joint()
        j.name = f"beam{sgn:+d}"
        j.type = mujoco.mjtJoint.mjJNT_SLIDE
        j.axis = [0, sgn, 0]
        j.stiffness = [kb, 0, 0]
        j.springref = BEAM_PRELOAD * MM
        j.damping = [2 * 0.5 * math.sqrt(kb * BEAM_MASS), 0, 0]
        j.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        j.range = [-0.2 * MM, 0.0]
        j.solref_limit, j.solimp_limit = solref, solimp
        yc = sgn * (pin_face + INTERFERENCE - TIP_R)
        capsule(beam, f"tips{sgn:+d}", TIP_R, (-pin_x[-1], yc, 0.35), (pin_x[-1], yc, 0.35), "rec")

    ee = spec.worldbody.add_body()
    ee.name = "ee"
    ee.pos = [0, 0, (WALL_TOP_Z + config.approach_mm) * MM]
    ee.mass, ee.inertia, ee.explicitinertial = EE_MASS, [1e-6] * 3, True
    jz = ee.add_joint()
    jz.name = "robot_z"
    jz.type = mujoco.mjtJoint.mjJNT_SLIDE
    jz.axis = [0, 0, 1]
    kz = config.robot_stiffness_n_per_mm / MM
    act = spec.add_actuator()
    act.name = "robot_z"
    act.target = "robot_z"
    act.trntype = mujoco.mjtTrn.mjTRN_JOINT
    act.set_to_position(kp=kz, kv=2 * 0.7 * math.sqrt(kz * (EE_MASS + PLUG_MASS)))

    plug = ee.add_body()
    plug.name = "plug"
    plug.pos = [offset_mm[0] * MM, offset_mm[1] * MM, 0]
    plug.mass, plug.inertia, plug.explicitinertial = PLUG_MASS, [1e-9] * 3, True
    for name, axis, k_mm in (
        ("film_x", [1, 0, 0], config.film_stiffness_n_per_mm[0]),
        ("film_y", [0, 1, 0], config.film_stiffness_n_per_mm[1]),
    ):
        k = k_mm * film_scale / MM
        j = plug.add_joint()
        j.name, j.type, j.axis = name, mujoco.mjtJoint.mjJNT_SLIDE, axis
        j.stiffness = [k, 0, 0]
        j.damping = [2 * config.film_damping_ratio * math.sqrt(k * PLUG_MASS), 0, 0]
    for sgn in (-1, 1):
        box(
            plug,
            f"plug_wall{sgn:+d}",
            [px, PLUG_WALL / 2, 0.3],
            [0, sgn * (py - PLUG_WALL / 2), 0.3],
            "plug",
        )
        capsule(
            plug,
            f"plug_edge_y{sgn:+d}",
            EDGE_R,
            (-px + EDGE_R, sgn * (py - EDGE_R), EDGE_R),
            (px - EDGE_R, sgn * (py - EDGE_R), EDGE_R),
            "plug",
        )
        capsule(
            plug,
            f"plug_edge_x{sgn:+d}",
            EDGE_R,
            (sgn * (px - EDGE_R), -py + EDGE_R, EDGE_R),
            (sgn * (px - EDGE_R), py - EDGE_R, EDGE_R),
            "plug",
        )
        box(
            plug,
            f"plug_end{sgn:+d}",
            [0.25, py - PLUG_WALL, 0.3],
            [sgn * (px - 0.25), 0, 0.3],
            "plug",
        )
        y = sgn * (py - PLUG_WALL)
        for i, x in enumerate(pin_x):
            capsule(plug, f"pin{sgn:+d}_{i:02d}", PIN_R, (x, y, 0.1), (x, y, 0.4), "plug")
    box(plug, "plug_top", [px, py, 0.05], [0, 0, 2 * pz - 0.05], "plug")
    site = plug.add_site()
    site.name = "ft"
    site.pos = [0, 0, 2 * pz * MM]
    for kind, name in (
        (mujoco.mjtSensor.mjSENS_FORCE, "force"),
        (mujoco.mjtSensor.mjSENS_TORQUE, "torque"),
    ):
        s = spec.add_sensor()
        s.name, s.type = name, kind
        s.objtype, s.objname = mujoco.mjtObj.mjOBJ_SITE, "ft"
    return spec


# ---- one push --------------------------------------------------------------------------------


@dataclass
class BtbPush:
    """Everything one push produced.

    Attributes
    ----------
    t : (S,) sensor sample times [s] from episode start
    readings : (S, 6) DynPick readings [N, N·m] (not tared; on the 1-LSB grid)
    tare_offset : (6,) mean of the readings during the tare window
    true_wrench : (S, 6) noise-free wrench at the sensor times
    series : (series_length,) tared Fz samples (the dataset's series)
    offset_mm : actual (dx, dy) of the plug from G
    mated : the plug reached the seat (within 0.01 mm)
    peak_force : largest true Fz [N] during the push
    stopped : "target", "limit" or "stroke"
    """

    t: np.ndarray
    readings: np.ndarray
    tare_offset: np.ndarray
    true_wrench: np.ndarray
    series: np.ndarray
    offset_mm: tuple[float, float]
    mated: bool
    peak_force: float
    stopped: str
    sim_time_s: float


def _sensor(config: BtbConfig):
    from assemblykit.sim.sensors import dynpick

    return dynpick(sample_rate=config.sensor_rate_hz)


class BtbTwin:
    """The scene of one push, stepped one sensor sample at a time.

    The randomisation is drawn from ``rng`` in :func:`push_once`'s order (friction, contact
    scale, film scale when ``randomise``, then the sensor's additive errors over the run),
    so a twin stepped under :func:`push_once`'s stop rule gives its results bit for bit.

    Parameters
    ----------
    config : BtbConfig
    offset_mm : (dx, dy)
        Actual plug offset from G [mm] (repeatability already added).
    rng : numpy.random.Generator
    randomise : bool, default True
    duration_s : float, optional
        Longest run from the first sample (sensor errors are drawn for it); default the
        collection's episode duration.

    Attributes
    ----------
    k : int
        Index of the newest sensor sample (0 at construction).
    t, readings, true_wrench : (S,), (S, 6), (S, 6)
        Sample times from the start [s], DynPick readings (not tared), noise-free wrench.
    cmd : float
        EE z position command [m] (0 at the start, ``approach_mm`` above the walls).
    peak_force, deepest : float
        Largest true Fz [N] and lowest EE z [m] at any physics step so far.
    """

    def __init__(
        self,
        config: BtbConfig,
        offset_mm: tuple[float, float],
        rng: np.random.Generator,
        *,
        randomise: bool = True,
        duration_s: float | None = None,
    ):
        import mujoco

        if randomise:
            mu = float(rng.uniform(*config.friction))
            cs = 1.0 + float(rng.uniform(-1, 1)) * config.contact_stiffness_spread
            fs = 1.0 + float(rng.uniform(-1, 1)) * config.film_stiffness_spread
        else:
            mu, cs, fs = float(np.mean(config.friction)), 1.0, 1.0
        self.config = config
        self._mj = mujoco
        self.model = build_btb_spec(
            config, offset_mm=offset_mm, friction=mu, contact_scale=cs, film_scale=fs
        ).compile()
        self.data = mujoco.MjData(self.model)
        self.sensor = _sensor(config)
        self.dt = self.model.opt.timestep
        self.period = 1.0 / config.sensor_rate_hz
        dur = config.episode_duration_s if duration_s is None else float(duration_s)
        self.n_samples = int(math.floor(dur / self.period + 1e-9)) + 1
        self.t = np.arange(self.n_samples) * self.period
        self._errors = self.sensor.additive_errors(self.t, 6, rng)
        self.steps_per_sample = max(1, int(round(self.period / self.dt)))
        self._jz = self.model.joint("robot_z").qposadr[0]
        self._plug = self.model.body("plug").id
        self.offset_mm = (float(offset_mm[0]), float(offset_mm[1]))
        self.readings = np.zeros((self.n_samples, 6))
        self.true_wrench = np.zeros((self.n_samples, 6))
        self.cmd = 0.0
        self._ramp: tuple[float, float, float, float | None] | None = None
        self.peak_force = 0.0
        self.deepest = 0.0
        self.k = 0
        self._read()

    #: EE z travel at which the plug sits on the seat [m].
    @property
    def seat_ee_z(self) -> float:
        return -(self.config.approach_mm + WALL_TOP_Z - SEAT_Z) * MM

    @property
    def ee_z(self) -> float:
        """Current EE z travel from the start [m] (negative: down)."""
        return float(self.data.qpos[self._jz])

    @property
    def time(self) -> float:
        return float(self.data.time)

    def seated(self) -> bool:
        """The plug is on the seat now (within 0.01 mm)."""
        return self.ee_z <= self.seat_ee_z + 0.01 * MM

    def _read(self) -> None:
        k = self.k
        w = -np.asarray(self.data.sensordata[:6], dtype=float)  # what the plug exerts
        self.true_wrench[k] = w
        self.readings[k] = self.sensor.digitise(w + self._errors[k])

    def ramp(self, t0: float, z0: float, speed_m_s: float, end: float | None = None) -> None:
        """Command ``z0 - speed * (t - t0)`` from the next physics step (evaluated at the
        step's end time), until ``end`` [m] is reached (None: until :meth:`hold`)."""
        self._ramp = (float(t0), float(z0), float(speed_m_s), end)

    def hold(self) -> None:
        """Hold the current command (drop the ramp in flight)."""
        self._ramp = None

    def moving(self) -> bool:
        return self._ramp is not None

    def set_offset(self, offset_mm: tuple[float, float]) -> None:
        """Move the plug to another offset from G (the XY stage; only clear of the walls)."""
        self.model.body_pos[self._plug, :2] = np.asarray(offset_mm, dtype=float) * MM
        self.offset_mm = (float(offset_mm[0]), float(offset_mm[1]))
        self._mj.mj_forward(self.model, self.data)

    def tick(self) -> None:
        """Run one sensor period and read the sensor (sample ``k + 1``)."""
        if self.k + 1 >= self.n_samples:
            raise ConfigError("BtbTwin ran past its duration_s; build it with a longer one")
        mj, m, d = self._mj, self.model, self.data
        dt = self.dt
        for _ in range(self.steps_per_sample):
            if self._ramp is not None:
                t0, z0, v, end = self._ramp
                c = z0 - v * (d.time + dt - t0)
                if end is not None and (c - end) * v <= 0:
                    c, self._ramp = end, None
                self.cmd = c
            d.ctrl[0] = self.cmd
            mj.mj_step(m, d)
            self.peak_force = max(self.peak_force, -float(d.sensordata[2]))
            self.deepest = min(self.deepest, float(d.qpos[self._jz]))
        self.k += 1
        self._read()


def push_once(
    config: BtbConfig,
    offset_mm: tuple[float, float],
    rng: np.random.Generator,
    *,
    randomise: bool = True,
) -> BtbPush:
    """Simulate one push at the actual offset ``offset_mm`` (repeatability already added):
    a :class:`BtbTwin` under the collection's stop rule."""
    twin = BtbTwin(config, offset_mm, rng, randomise=randomise)
    period, n_samples = twin.period, twin.n_samples
    n_tare = max(1, int(round(config.tare_s / period)))
    v = config.speed_mm_s * MM
    readings = twin.readings
    offset = np.zeros(6)
    moving, stopped = False, "stroke"
    for k in range(n_samples):
        if k > 0:
            twin.tick()
        if k + 1 == n_tare:
            offset = readings[:n_tare].mean(axis=0)
            twin.ramp(config.tare_s, 0.0, v)
            moving = True
        elif moving:
            fz = readings[k, 2] - offset[2]
            stop = btb_stop_rule(fz, config)
            if stop:
                twin.hold()
                moving = False
                stopped = stop
    tared_fz = readings[:, 2] - offset[2]
    series = btb_series(twin.t, tared_fz, twin.t[n_tare - 1], config)
    return BtbPush(
        t=twin.t,
        readings=readings,
        tare_offset=offset,
        true_wrench=twin.true_wrench,
        series=series,
        offset_mm=(float(offset_mm[0]), float(offset_mm[1])),
        mated=bool(twin.deepest <= twin.seat_ee_z + 0.01 * MM),  # plug within 0.01 mm of seat
        peak_force=twin.peak_force,
        stopped=stopped,
        sim_time_s=twin.time,
    )


def btb_stop_rule(fz: float, config: BtbConfig) -> str:
    """The push's stop rule on a tared Fz reading: ``"target"`` at the target force,
    ``"limit"`` one sensor period before the force could pass the limit, ``""`` go on."""
    period = 1.0 / config.sensor_rate_hz
    rise = config.robot_stiffness_n_per_mm * config.speed_mm_s * period
    if fz >= config.target_force_n:
        return "target"
    if fz + rise >= config.force_limit_n:
        return "limit"
    return ""


def btb_series(
    t: np.ndarray, tared_fz: np.ndarray, t_start: float, config: BtbConfig
) -> np.ndarray:
    """The dataset's series: ``series_length`` samples of tared Fz at equal times over the
    nominal push duration from ``t_start`` (sample k at the (k+1)/L point; the newest
    sample at or before each time)."""
    t = np.asarray(t, dtype=float)
    t_push = (
        t_start
        + (np.arange(1, config.series_length + 1) / config.series_length) * config.push_duration_s
    )
    idx = np.clip(np.searchsorted(t, t_push + 1e-12, side="right") - 1, 0, len(t) - 1)
    return np.asarray(tared_fz)[idx]


def _push_rng(config: BtbConfig, point_index: int, rep: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([config.seed, point_index, rep]))


def _template(config: BtbConfig):
    from assemblykit.data import Dataset

    n_classes = len(CLASS_NAMES) + (1 if config.outside_repetitions else 0)
    names = (CLASS_NAMES + (OUTSIDE_CLASS,))[:n_classes]
    return Dataset(
        X=np.zeros((0, 1, config.series_length), np.float32),
        y=np.zeros(0, np.int64),
        class_names=names,
        targets=np.zeros((0, len(TARGET_NAMES)), np.float32),
        target_names=TARGET_NAMES,
        target_units=TARGET_UNITS,
        groups=np.zeros(0, np.int64),
        channel_names=("Fz",),
        channel_units=("N",),
        sample_rate=config.series_length / config.push_duration_s,
        meta={
            "task": "btb",
            "scene": "btb",
            "config": config.to_dict(),
            "series": "tared DynPick Fz, 50 equal-time samples over the nominal push",
            "groups": "commanded grid point index",
        },
    )


def _episode(params: dict[str, Any]):
    """One push as a 1-sample Dataset (top level, picklable for process pools and Ray)."""
    from assemblykit.data import Dataset

    config = BtbConfig.from_dict(params["config"])
    rng = _push_rng(config, params["index"], params["rep"])
    r = config.repeatability_mm
    dx = params["dx"] + float(rng.uniform(-r, r))
    dy = params["dy"] + float(rng.uniform(-r, r))
    push = push_once(config, (dx, dy), rng)
    cls = int(region_class(params["dx"], params["dy"], config))
    tmpl = _template(config)
    return Dataset(
        X=push.series[None, None, :],
        y=np.array([cls]),
        class_names=tmpl.class_names,
        targets=np.array(
            [[params["dx"], params["dy"], dx, dy, float(push.mated), push.peak_force]]
        ),
        target_names=TARGET_NAMES,
        target_units=TARGET_UNITS,
        groups=np.array([params["index"]]),
        channel_names=tmpl.channel_names,
        channel_units=tmpl.channel_units,
        sample_rate=tmpl.sample_rate,
        meta={"sim_time_s": push.sim_time_s},
    )


def episode_params(config: BtbConfig) -> tuple[list[dict[str, Any]], list[str]]:
    """Params and keys of every push of a collection, in recording order."""
    cfg = config.to_dict()
    params, keys = [], []
    for p in collection_points(config):
        for rep in range(p["repetitions"]):
            params.append(
                {"config": cfg, "index": p["index"], "dx": p["dx"], "dy": p["dy"], "rep": rep}
            )
            keys.append(f"p{p['index']:04d}_r{rep:03d}")
    return params, keys


@SCENES.register("btb", seed=0, kind="connector")
def simulate_btb(
    config: BtbConfig | None = None,
    out: str | Path | None = None,
    *,
    workers: int = 1,
    ray_address: str | None = None,
    progress: bool = True,
):
    """Collect the BtB dataset (seed 000 protocol) with the MuJoCo twin.

    Parameters
    ----------
    config : BtbConfig, default BtbConfig()
    out : path, optional
        HDF5 file (resumable; the resolved config is in its metadata).
    workers, ray_address, progress
        See :func:`assemblykit.sim.record.run_episodes`.

    Returns
    -------
    Dataset
        X (n, 1, series_length) tared Fz [N]; y region class; targets dx_cmd, dy_cmd, dx, dy
        [mm], mated, peak_force [N]; groups = grid point.
    """
    from assemblykit.data import Dataset, load_dataset
    from assemblykit.sim.record import run_episodes

    config = BtbConfig() if config is None else config
    if not isinstance(config, BtbConfig):
        raise ConfigError(f"simulate_btb needs a BtbConfig, got {type(config).__name__}")
    params, keys = episode_params(config)
    template = _template(config)
    if out is not None:
        out = Path(out)
        for p in (out.with_name(out.name + ".partial"), out):
            if p.exists():
                old = load_dataset(p).meta.get("config")
                if old != config.to_dict():
                    raise ConfigError(
                        f"{p} was recorded with a different BtbConfig; delete it or choose another --out"
                    )
                break
    results = run_episodes(
        _episode,
        params,
        out=out,
        template=template,
        keys=keys,
        workers=workers,
        ray_address=ray_address,
        progress=progress,
        description="btb pushes",
        keep_results=out is None,
    )
    if out is not None:
        return load_dataset(out)
    ds = Dataset.concat(results)
    ds.meta = dict(template.meta)
    return ds


def write_dynpick_stream(
    config: BtbConfig,
    path: str | Path,
    *,
    offset_mm: tuple[float, float] = (0.0, 0.0),
    seed: int = 0,
    calibration: Any = None,
) -> BtbPush:
    """Simulate one push and write its raw 6-axis sensor stream as DynPick frames.

    The twin's readings (already on the sensor's 1-LSB grid) are converted back to detected
    values with ``calibration`` (nominal zero points and sensitivities by default) and
    written as ``N Fx Fy Fz Mx My Mz CRLF`` frames, record numbers 0..9 cycling; reading the
    file with :func:`assemblykit.ingest.dynpick.read_dynpick` gives the same readings.
    Returns the push (its ``readings`` are what the file holds).
    """
    from assemblykit.ingest.dynpick import DynPickCalibration, write_frames

    cal = calibration or DynPickCalibration()
    push = push_once(config, offset_mm, np.random.default_rng(seed))
    write_frames(path, cal.to_lsb(push.readings))
    return push

"""Multi-pin circular connector (MPCC) twin and its image data collection (seed 003).

Scene (built in code with :class:`mujoco.MjSpec`; world frame = the robot's base frame,
metres; connector dimensions in mm in the config)
----------------------------------------------------------------------------------------
- **Arm**: a UR5e-like 6-DoF arm (:mod:`assemblykit.sim._ur5e`: UR's DH lengths, ±360°
  joint limits, rated torques) with gravity compensation and a Cartesian impedance at the
  TCP pulling it to a mocap reference frame (:func:`assemblykit.sim.iiwa.add_cartesian_impedance`).
- **Gripper**: a parallel gripper (Robotiq 2F-85-like palm and two fingers, visual) that
  holds the **female** connector by its rear body, mating face down. As in both papers
  (seed 003 §3.1, §4.1; seed 002 §4.1) the robot carries the female to the male, which is
  fixed on the assembly panel. The **TCP** is the centre of the female's mating face; at
  the commanded orientation its axes are the world's x, y and z pointing down.
- **Female** (Y2-3TK-like, Ø22.7 mm): 3 holes on an equilateral triangle of side
  ``spacing`` (5 mm). Collision geometry: each hole is a ring of ``RING_SECTORS`` (16)
  convex prisms (annulus sectors, mesh convex hulls) whose inner faces are tangent to the
  hole circle, ``hole_depth`` (12 mm) deep, reaching ``RING_OUTER_MM`` (3 mm) from the hole
  centre, so neighbouring rings overlap and a pin offset by up to the triangle's
  circumradius + 1 mm always lands on a ring. A coupling ring (hinge joint ``ring`` about the
  connector axis, position actuator ``ring``) for the fastening turn. Two yaw markers on the
  rear cap: a yellow and a red dot on opposite sides (``YAW_MARKERS``), so the direction
  red -> yellow gives the yaw over 360°.
- **Male** (Ø31 mm flange) on the assembly panel: 3 pins (cylinders with a 45° chamfered
  tip, ``PIN_CHAMFER_MM``, a convex frustum) ``pin_length`` (10 mm) above the insulator
  face, which is the end stop (collision cylinder). The hole entrances carry a 45° lead-in
  of ``HOLE_CHAMFER_MM``; a pin is caught when its offset is below clearance + both
  chamfers (0.8 mm for ``seed003`` = seed 003's success tolerance, 0.65 mm for
  ``seed002``) and lands on the female's face beyond. The shell is visual only and stops
  4 mm below the pin tips.
- **Parameter sets** (:data:`CONNECTORS`): ``seed003`` Ø2.5 mm holes, Ø2 mm pins 10 mm long
  (seed 003 §1, §4.1); ``seed002`` Ø2 mm holes, Ø1.8 mm probes (seed 002 §1; the probe
  length is not given there, 10 mm is used).
- **Panels**: a material panel with the calibration board (9 black circles Ø12 mm on a 3 x 3
  grid of ``BOARD_PITCH_MM`` = 30 mm, seed 003 Fig. 3; :meth:`MpccScene.board_circle_centres`
  gives their world coordinates) and a spare female lying face down at a random yaw (for the
  localisation / yaw step of seed 003 §3.1), and the assembly panel carrying the male.
- **Cameras** on the end-effector (seed 003 §3.2.1): ``cam_x`` looks along the robot's +x
  axis and ``cam_y`` along +y at the mating interface, ``camera_distance_mm`` away and
  slightly above it; image right is world -y for ``cam_x`` and +x for ``cam_y``, image up
  is world +z. ``cam_top`` looks straight down beside the gripper (image up = world +x,
  right = world -y) for the calibration board and the spare female.

Only the female's rings and the male's pins and insulator collide; everything else is
visual. Physics step ``timestep`` (1 ms), implicit-fast integration.

Randomisation per episode (``SeedSequence([seed, episode])``): key light direction,
colour and intensity, fill light, ambient and headlight; table, panel (checker texture
repeat), board, aluminium and insulator colours; the male's position on the panel (std
``male_position_std_mm``); camera mount error (``camera_jitter_mm``, ``camera_jitter_deg``);
the spare female's pose. Applied to the compiled model (:meth:`MpccScene.randomise`), so one
compiled scene serves every episode of a worker.

Data (seed 003 §4.3.1)
----------------------
An episode is one randomisation draw: the reference (standard) image pair at the aligned
pose (the female's axis on the male's, its face ``hover_mm`` above the pin tips) and
``samples_per_episode`` deviation pairs at offsets ``(dx, dy)`` uniform in
``±max_offset_mm`` (2.6 mm). One sample = one deviation:

- ``images`` (n, 12, H, W) uint8: ``[ref cam_x RGB, ref cam_y RGB, dev cam_x RGB, dev cam_y
  RGB]`` (``meta["image_layout"]`` names each channel); with ``masks=True`` four more
  channels follow, the segmentation labels of ``[ref cam_x, ref cam_y, dev cam_x, dev
  cam_y]`` (0 background, 1 female, 2 male: MuJoCo's segmentation rendering, the
  background-removal step that seed 002 does with FastSAM); ``remove_background=True``
  blacks out every RGB pixel outside the connector masks.
- ``targets`` (n, 2) ``("dx", "dy")``: the deviation pose minus the aligned pose along the
  robot's x and y, scaled from [-2.6, 2.6] mm to [0, 1] by ``t = (d + 2.6) / 5.2``
  (``meta["target_scale"]``); :func:`offsets_mm` inverts it, :func:`deviation_offsets`
  recomputes the raw mm from the seed. The move that aligns is ``-d``.
- ``X`` (n, 1, 1) zeros, channel ``"none"``: the Dataset container requires X; the data are
  the images.
- ``groups``: episode index (samples sharing a reference never straddle a split); the 7:2:1
  split of the paper is ``train_val_test_split(len(ds), (7, 2, 1), groups=ds.groups)``.

Rendering needs an OpenGL context: on a machine without a display set ``MUJOCO_GL=egl``
before ``mujoco`` is first imported (:func:`ensure_offscreen_gl`). Do not import torch's
triton after an EGL context exists in the same process (both bring an LLVM; that order
crashes): :func:`simulate_mpcc` therefore always renders in spawned worker processes.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import mujoco
import numpy as np

from assemblykit.config import Config
from assemblykit.errors import ConfigError, DataError
from assemblykit.registry import SCENES
from assemblykit.sim._ur5e import N_JOINTS, Q_HOME, add_ur5e, solve_ik
from assemblykit.sim.iiwa import add_cartesian_impedance

__all__ = [
    "BOARD_PITCH_MM",
    "CAMERAS",
    "CONNECTORS",
    "ConnectorParams",
    "EpisodeDraw",
    "MpccConfig",
    "MpccScene",
    "R_TCP",
    "YAW_MARKERS",
    "deviation_offsets",
    "ensure_offscreen_gl",
    "episode_draw",
    "episode_params",
    "image_layout",
    "mpcc_episode",
    "offsets_mm",
    "plot_mpcc_samples",
    "scale_offsets",
    "simulate_mpcc",
    "unscale_targets",
]

#: The two cameras of seed 003 §3.2.1 (the third, ``cam_top``, is for the board).
CAMERAS = ("cam_x", "cam_y")
#: Commanded TCP orientation: x along the world's x, z pointing down.
R_TCP = np.diag([1.0, -1.0, -1.0])
RING_SECTORS = 16
RING_OUTER_MM = 3.0
HOLE_DEPTH_MM = 12.0
# 45° chamfers on the pin tips and the hole entrances [mm]: a pin is caught (slides in) when
# its offset is below clearance + both chamfers, 0.8 mm for seed003 = seed 003's tolerance
PIN_CHAMFER_MM = 0.25
HOLE_CHAMFER_MM = 0.3
BOARD_PITCH_MM = 30.0
BOARD_CIRCLE_DIAMETER_MM = 12.0
#: Yaw markers on the female's rear cap, (x, y) in the female frame [mm].
YAW_MARKERS = {"yellow": (6.0, 0.0), "red": (-6.0, 0.0)}
LABELS = {"background": 0, "female": 1, "male": 2}

# layout of the world [m]
PANEL_TOP_Z = 0.02
MALE_XY = (0.40, 0.15)
MATERIAL_XY = (0.40, -0.20)
BOARD_XY = (0.36, -0.20)
SPARE_XY = (0.475, -0.20)
MALE_FACE_ABOVE_PANEL = 0.009  # insulator face (pin roots) above the panel top
TOOL_TCP_Z = 0.142  # flange to female face along the tool axis
FEMALE_LENGTH = 0.042


@dataclass(frozen=True)
class ConnectorParams:
    """Pin and hole geometry of one connector model [mm]."""

    name: str
    hole_diameter_mm: float
    pin_diameter_mm: float
    pin_length_mm: float
    spacing_mm: float
    source: str

    @property
    def clearance_mm(self) -> float:
        """Radial clearance of a centred pin in its hole."""
        return (self.hole_diameter_mm - self.pin_diameter_mm) / 2.0

    def pin_positions_mm(self) -> np.ndarray:
        """(3, 2) pin / hole centres on an equilateral triangle of side ``spacing_mm``."""
        r = self.spacing_mm / np.sqrt(3.0)
        ang = np.deg2rad([90.0, 210.0, 330.0])
        return np.stack([r * np.cos(ang), r * np.sin(ang)], axis=1)


CONNECTORS: dict[str, ConnectorParams] = {
    "seed003": ConnectorParams(
        "seed003", 2.5, 2.0, 10.0, 5.0, "seed 003 §1/§4.1: Y2-3TK, Ø2.5 mm holes, Ø2 mm pins 10 mm"
    ),
    "seed002": ConnectorParams(
        "seed002", 2.0, 1.8, 10.0, 5.0, "seed 002 §1: YP21-3, Ø2 mm holes, Ø1.8 mm probes"
    ),
}


def ensure_offscreen_gl() -> None:
    """Use EGL for MuJoCo's offscreen rendering when there is no display.

    Must run before ``mujoco`` is first imported in a process (it reads ``MUJOCO_GL``
    then); a ``MUJOCO_GL`` already set is kept. Same rule as
    ``assemblykit.control._gl`` (not imported: the twin does not depend on control).
    """
    if not os.environ.get("DISPLAY") and "MUJOCO_GL" not in os.environ:
        os.environ["MUJOCO_GL"] = "egl"
        os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


# ---- config -----------------------------------------------------------------------------


def _number(owner: str, name: str, v: Any, *, lo: float = 0.0, strict: bool = True) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
        raise ConfigError(f"{owner}.{name} must be a number, got {v!r}")
    if (v <= lo) if strict else (v < lo):
        raise ConfigError(f"{owner}.{name} must be {'>' if strict else '>='} {lo}, got {v!r}")
    return float(v)


def _integer(owner: str, name: str, v: Any, lo: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        raise ConfigError(f"{owner}.{name} must be an int >= {lo}, got {v!r}")
    return v


@dataclasses.dataclass
class MpccConfig(Config):
    """MPCC image data collection (seed 003 §4.3.1); lengths in mm unless named ``_m``.

    Parameters
    ----------
    seed : int, default 0
        Root of every random draw.
    connector : {"seed003", "seed002"}, default "seed003"
        Pin / hole parameter set (:data:`CONNECTORS`).
    n_episodes : int, default 600
        Randomisation draws, each with its own reference image pair.
    samples_per_episode : int, default 20
        Deviation pairs per episode (600 x 20 = the paper's 12,000 samples).
    max_offset_mm : float, default 2.6
        Deviations are uniform in ``±max_offset_mm`` on x and y; also the target scale.
    hover_mm : float, default 3.0
        Gap between the female's face and the pin tips at the imaged poses.
    height, width : int, default 128
        Image size (the paper feeds 224 x 224 crops: set 224 for the paper config).
    fovy_deg : float, default 34
        Vertical field of view of ``cam_x`` / ``cam_y``.
    camera_distance_mm : float, default 95
        Horizontal distance from each camera to the connector axis.
    camera_height_mm : float, default 12
        Camera height above the female's face (it looks slightly down at the interface).
    masks : bool, default False
        Append the 4 segmentation-label channels to ``images`` (see the module docstring).
    remove_background : bool, default False
        Zero the RGB pixels outside the connector masks (background removal).
    light_variation, colour_variation : bool, default True
        Randomise lighting / colours and textures per episode.
    pixel_noise : float, default 2.0
        Std of Gaussian sensor noise added to every RGB value (0..255 scale).
    male_position_std_mm : float, default 2.0
        Std of the male's position on the assembly panel per axis (the reference pose
        follows it: the aligned pose is defined by the actual male).
    camera_jitter_mm, camera_jitter_deg : float, default 0.5, 0.5
        Std of the camera mounting error per episode (position per axis, rotation).
    timestep : float, default 0.001
        Physics step [s] (at most 2 ms).
    friction : float, default 0.3
        Coulomb friction between pins and holes.
    contact_timeconst : float, default 0.004
        MuJoCo ``solref`` time constant of the pin / hole contacts [s] (>= 2 timestep).
    cart_stiffness, cart_damping : list of 6 float
        Cartesian impedance at the TCP: x, y, z [N/m, N·s/m], rotations [N·m/rad, N·m·s/rad].
    """

    config_type: ClassVar[str] = "mpcc"

    seed: int = 0
    connector: str = "seed003"
    n_episodes: int = 600
    samples_per_episode: int = 20
    max_offset_mm: float = 2.6
    hover_mm: float = 3.0
    height: int = 128
    width: int = 128
    fovy_deg: float = 34.0
    camera_distance_mm: float = 95.0
    camera_height_mm: float = 12.0
    masks: bool = False
    remove_background: bool = False
    light_variation: bool = True
    colour_variation: bool = True
    pixel_noise: float = 2.0
    male_position_std_mm: float = 2.0
    camera_jitter_mm: float = 0.5
    camera_jitter_deg: float = 0.5
    timestep: float = 0.001
    friction: float = 0.3
    contact_timeconst: float = 0.004
    cart_stiffness: list[float] = dataclasses.field(
        default_factory=lambda: [4000.0, 4000.0, 4000.0, 150.0, 150.0, 150.0]
    )
    cart_damping: list[float] = dataclasses.field(
        default_factory=lambda: [300.0, 300.0, 300.0, 3.0, 3.0, 3.0]
    )

    def __post_init__(self) -> None:
        o = "MpccConfig"
        self.seed = _integer(o, "seed", self.seed, 0)
        if self.connector not in CONNECTORS:
            raise ConfigError(
                f"{o}.connector must be one of {sorted(CONNECTORS)}, got {self.connector!r}"
            )
        self.n_episodes = _integer(o, "n_episodes", self.n_episodes, 1)
        self.samples_per_episode = _integer(o, "samples_per_episode", self.samples_per_episode, 1)
        for name in ("height", "width"):
            v = _integer(o, name, getattr(self, name), 16)
            if v > 2048:
                raise ConfigError(f"{o}.{name} must be <= 2048, got {v}")
        for name in ("max_offset_mm", "hover_mm", "camera_distance_mm", "contact_timeconst"):
            setattr(self, name, _number(o, name, getattr(self, name)))
        for name in (
            "camera_height_mm",
            "pixel_noise",
            "male_position_std_mm",
            "camera_jitter_mm",
            "camera_jitter_deg",
            "friction",
        ):
            setattr(self, name, _number(o, name, getattr(self, name), strict=False))
        self.fovy_deg = _number(o, "fovy_deg", self.fovy_deg)
        if not self.fovy_deg < 120:
            raise ConfigError(f"{o}.fovy_deg must be in (0, 120), got {self.fovy_deg}")
        self.timestep = _number(o, "timestep", self.timestep)
        if self.timestep > 0.002:
            raise ConfigError(f"{o}.timestep must be in (0, 0.002] s, got {self.timestep}")
        if self.contact_timeconst < 2 * self.timestep:
            raise ConfigError(
                f"{o}.contact_timeconst must be >= 2 * timestep (MuJoCo's stability limit), "
                f"got {self.contact_timeconst} with timestep {self.timestep}"
            )
        for name in ("masks", "remove_background", "light_variation", "colour_variation"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"{o}.{name} must be true or false, got {getattr(self, name)!r}")
        for name in ("cart_stiffness", "cart_damping"):
            try:
                v = [float(x) for x in getattr(self, name)]
            except (TypeError, ValueError):
                v = []
            if len(v) != 6 or min(v) <= 0:
                raise ConfigError(f"{o}.{name} must be 6 numbers > 0, got {getattr(self, name)!r}")
            setattr(self, name, v)

    @property
    def params(self) -> ConnectorParams:
        """The connector's pin / hole geometry."""
        return CONNECTORS[self.connector]

    @property
    def n_samples(self) -> int:
        return self.n_episodes * self.samples_per_episode

    @classmethod
    def quick(cls, **overrides: Any) -> MpccConfig:
        """A small run: 4 episodes x 5 samples at 96 x 96."""
        kw: dict[str, Any] = dict(n_episodes=4, samples_per_episode=5, height=96, width=96)
        kw.update(overrides)
        return cls(**kw)


# ---- randomisation ----------------------------------------------------------------------


@dataclass(frozen=True)
class EpisodeDraw:
    """The random draws of one episode (all recomputable from ``(seed, episode)``)."""

    key_dir: tuple[float, float, float]
    key_diffuse: tuple[float, float, float]
    key_ambient: float
    fill_pos: tuple[float, float, float]
    fill_diffuse: float
    headlight: float
    colours: dict[str, tuple[float, float, float, float]]
    panel_texrepeat: float
    male_offset_mm: tuple[float, float]
    camera_offsets_mm: tuple[tuple[float, float, float], ...]
    camera_rotvecs_deg: tuple[tuple[float, float, float], ...]
    spare_xy_mm: tuple[float, float]
    spare_yaw_rad: float

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


_BASE_COLOURS = {
    "table": (0.55, 0.45, 0.35, 1.0),
    "wall": (0.8, 0.8, 0.75, 1.0),
    "panel": (0.25, 0.45, 0.75, 1.0),
    "board": (0.95, 0.95, 0.95, 1.0),
    "circle": (0.05, 0.05, 0.05, 1.0),
    "aluminium": (0.72, 0.73, 0.75, 1.0),
    "insulator": (0.15, 0.35, 0.8, 1.0),
    "gold": (0.85, 0.7, 0.3, 1.0),
    "yellow": (1.0, 0.9, 0.0, 1.0),
    "red": (0.9, 0.05, 0.05, 1.0),
    "gripper": (0.2, 0.2, 0.22, 1.0),
}


def episode_draw(config: MpccConfig, episode: int) -> EpisodeDraw:
    """The randomisation of ``episode`` (``SeedSequence([seed, episode])``, first child)."""
    rng = np.random.default_rng(np.random.SeedSequence([config.seed, int(episode)]).spawn(2)[0])
    az, el = rng.uniform(0, 2 * np.pi), rng.uniform(np.deg2rad(35), np.deg2rad(80))
    key_dir = -np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    key = rng.uniform(0.35, 0.9) * (1 + rng.uniform(-0.12, 0.12, 3))
    fill = (rng.uniform(0.1, 0.7), rng.uniform(-0.3, 0.4), rng.uniform(0.4, 0.9))
    lights = dict(
        key_dir=tuple(key_dir.tolist()),
        key_diffuse=tuple(np.clip(key, 0, 1).tolist()),
        key_ambient=float(rng.uniform(0.05, 0.3)),
        fill_pos=tuple(float(v) for v in fill),
        fill_diffuse=float(rng.uniform(0.1, 0.5)),
        headlight=float(rng.uniform(0.0, 0.3)),
    )
    if not config.light_variation:
        lights = dict(
            key_dir=(-0.3, -0.2, -0.93),
            key_diffuse=(0.7, 0.7, 0.7),
            key_ambient=0.2,
            fill_pos=(0.4, 0.0, 0.7),
            fill_diffuse=0.3,
            headlight=0.1,
        )
    colours = {}
    for name, base in _BASE_COLOURS.items():
        b = np.asarray(base[:3])
        if name in ("table", "panel", "wall"):
            c = rng.uniform(0.1, 0.9, 3)  # any colour: the background varies most
        elif name in ("board", "aluminium"):
            c = b * rng.uniform(0.8, 1.05) + rng.uniform(-0.03, 0.03, 3)
        else:
            c = b + rng.uniform(-0.08, 0.08, 3)
        colours[name] = tuple(np.clip(c if config.colour_variation else b, 0, 1).tolist()) + (1.0,)
    texrepeat = float(rng.uniform(2.0, 8.0)) if config.colour_variation else 4.0
    male = rng.normal(0.0, config.male_position_std_mm, 2)
    cam_off = rng.normal(0.0, config.camera_jitter_mm, (3, 3))
    cam_rot = rng.normal(0.0, config.camera_jitter_deg, (3, 3))
    spare = rng.uniform(-15.0, 15.0, 2)
    yaw = rng.uniform(-np.pi, np.pi)
    return EpisodeDraw(
        **lights,
        colours=colours,
        panel_texrepeat=texrepeat,
        male_offset_mm=(float(male[0]), float(male[1])),
        camera_offsets_mm=tuple(tuple(float(v) for v in r) for r in cam_off),
        camera_rotvecs_deg=tuple(tuple(float(v) for v in r) for r in cam_rot),
        spare_xy_mm=(float(spare[0]), float(spare[1])),
        spare_yaw_rad=float(yaw),
    )


def deviation_offsets(config: MpccConfig, episode: int | None = None) -> np.ndarray:
    """Commanded deviations [mm]: (samples_per_episode, 2) of one episode, or (n, 2) of all.

    Uniform in ``±max_offset_mm`` from ``SeedSequence([seed, episode])``'s second child.
    """
    eps = range(config.n_episodes) if episode is None else [int(episode)]
    out = []
    m = config.max_offset_mm
    for i in eps:
        rng = np.random.default_rng(np.random.SeedSequence([config.seed, i]).spawn(2)[1])
        out.append(rng.uniform(-m, m, (config.samples_per_episode, 2)))
    return np.concatenate(out)


def scale_offsets(d_mm: Any, max_offset_mm: float = 2.6) -> np.ndarray:
    """Seed 003 §4.3.1: map [-max, max] mm linearly to [0, 1]: ``t = (d + max) / (2 max)``."""
    return (np.asarray(d_mm, dtype=float) + max_offset_mm) / (2.0 * max_offset_mm)


def unscale_targets(t: Any, max_offset_mm: float = 2.6) -> np.ndarray:
    """Inverse of :func:`scale_offsets`: ``d = t * 2 max - max`` [mm]."""
    return np.asarray(t, dtype=float) * (2.0 * max_offset_mm) - max_offset_mm


def offsets_mm(ds: Any) -> np.ndarray:
    """The raw deviations (n, 2) [mm] of an mpcc Dataset, from its targets and scale."""
    try:
        m = float(ds.meta["target_scale"]["max_offset_mm"])
    except (KeyError, TypeError):
        raise DataError("dataset has no meta['target_scale']: not an mpcc dataset") from None
    return unscale_targets(ds.targets, m)


# ---- scene ------------------------------------------------------------------------------


def _look_at(pos: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Camera rotation (columns x, y, z; MuJoCo looks along -z, image up = +y)."""
    f = target - pos
    f = f / np.linalg.norm(f)
    y = up - (up @ f) * f
    y = y / np.linalg.norm(y)
    z = -f
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=1)


def _quat(mat: np.ndarray) -> list[float]:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(mat, dtype=float).ravel())
    return q.tolist()


def _sector_vertices(
    r_in: float, r_out: float, k: int, depth: float, chamfer: float
) -> list[float]:
    """Annulus sector ``k`` of ``RING_SECTORS`` as a convex prism, ``depth`` deep, with a 45°
    lead-in ``chamfer`` on its inner edge at the face (z = 0). Its flat sides are tangent
    chords of the circles (vertices at ``r / cos(half angle)``), so the hole's narrowest
    radius is exactly ``r_in``."""
    half = np.pi / RING_SECTORS
    c = 2 * half * k
    section = ((r_in + chamfer, 0.0), (r_out, 0.0), (r_out, depth), (r_in, depth), (r_in, chamfer))
    v = []
    for a in (c - half, c + half):
        for r, z in section:
            rr = r / np.cos(half)
            v += [rr * np.cos(a), rr * np.sin(a), z]
    return v


def _frustum_vertices(r_base: float, r_top: float, height: float, n: int = 24) -> list[float]:
    """A truncated cone (the chamfered pin tip), base at z = 0."""
    a = 2 * np.pi * np.arange(n) / n
    v = []
    for r, z in ((r_base, 0.0), (r_top, height)):
        for ai in a:
            v += [r * np.cos(ai), r * np.sin(ai), z]
    return v


def _cylinder(body, name, radius, z0, z1, material, *, xy=(0.0, 0.0), group=0):
    return body.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[radius, (z1 - z0) / 2, 0],
        pos=[xy[0], xy[1], (z0 + z1) / 2],
        material=material,
        contype=0,
        conaffinity=0,
        group=group,
        mass=0,
    )


def _add_female_visual(body, prefix: str) -> None:
    """Housing, insert and yaw markers of a female in its frame (z from the face, m)."""
    mm = 1e-3
    _cylinder(body, f"{prefix}insulator", 7.5 * mm, 0.2 * mm, 12 * mm, "insulator")
    _cylinder(body, f"{prefix}sleeve", 10 * mm, 1.0 * mm, 9 * mm, "aluminium")
    _cylinder(body, f"{prefix}rear", 9 * mm, 21 * mm, FEMALE_LENGTH, "aluminium")
    for colour, (x, y) in YAW_MARKERS.items():
        _cylinder(
            body,
            f"{prefix}marker_{colour}",
            1.6 * mm,
            FEMALE_LENGTH,
            FEMALE_LENGTH + 0.3 * mm,
            colour,
            xy=(x * mm, y * mm),
        )


def _build_spec(cfg: MpccConfig, *, grasp: Any = None) -> mujoco.MjSpec:
    """The scene's spec. ``grasp``, if given, replaces the rigid grasp: it is called as
    ``grasp(spec, tool, female)`` after the female body is built (attached to ``tool`` at
    the TCP) and adds the fingers and the female's joints itself (used by
    :mod:`assemblykit.sim.caec`); without it the visual fingers of this module are added."""
    mm = 1e-3
    p = cfg.params
    spec = mujoco.MjSpec()
    spec.modelname = f"mpcc_{p.name}"
    spec.compiler.degree = False
    spec.option.timestep = cfg.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.visual.global_.offwidth = max(640, cfg.width)
    spec.visual.global_.offheight = max(480, cfg.height)
    spec.visual.quality.offsamples = 0  # no MSAA: faster on a software renderer
    spec.visual.map.znear = 0.002  # metres x extent: near plane a few cm for the close cameras

    spec.add_texture(
        name="checker",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        width=64,
        height=64,
        rgb1=[1.0, 1.0, 1.0],
        rgb2=[0.7, 0.7, 0.7],
    )
    for name, rgba in _BASE_COLOURS.items():
        mat = spec.add_material(name=name, rgba=list(rgba))
        if name in ("table", "panel"):
            mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "checker"
            mat.texrepeat = [4.0, 4.0]
        if name in ("aluminium", "gold"):
            mat.specular, mat.shininess = 0.6, 0.6
    wb = spec.worldbody
    wb.add_light(
        name="key",
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        pos=[0.4, 0.0, 1.5],
        dir=[-0.3, -0.2, -0.93],
        diffuse=[0.7, 0.7, 0.7],
        ambient=[0.2, 0.2, 0.2],
        castshadow=False,
    )
    wb.add_light(
        name="fill",
        type=mujoco.mjtLightType.mjLIGHT_SPOT,
        pos=[0.4, 0.0, 0.7],
        dir=[0.0, 0.0, -1.0],
        diffuse=[0.3, 0.3, 0.3],
        cutoff=60.0,
        castshadow=False,
    )
    wb.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.9, 0.9, 0.01],
        pos=[0.3, 0.0, -0.01],
        material="table",
        contype=0,
        conaffinity=0,
    )
    for name, pos, half in (  # lab walls behind the work area (what cam_x / cam_y face)
        ("wall_x", (1.2, 0.0, 0.6), (0.01, 1.2, 0.6)),
        ("wall_y", (0.3, 1.0, 0.6), (0.9, 0.01, 0.6)),
    ):
        wb.add_geom(
            name=name,
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=list(half),
            pos=list(pos),
            material="wall",
            contype=0,
            conaffinity=0,
        )
    for name, xy, half in (
        ("assembly_panel", MALE_XY, (0.10, 0.08)),
        ("material_panel", MATERIAL_XY, (0.13, 0.10)),
    ):
        wb.add_geom(
            name=name,
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[half[0], half[1], PANEL_TOP_Z / 2],
            pos=[xy[0], xy[1], PANEL_TOP_Z / 2],
            material="panel",
            contype=0,
            conaffinity=0,
        )
    # calibration board (seed 003 Fig. 3): 3 x 3 circles on the material panel
    board = wb.add_body(name="board", pos=[BOARD_XY[0], BOARD_XY[1], PANEL_TOP_Z])
    board.add_geom(
        name="board",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.06, 0.06, 0.0005],
        pos=[0, 0, 0.0005],
        material="board",
        contype=0,
        conaffinity=0,
    )
    for i in range(3):
        for j in range(3):
            _cylinder(
                board,
                f"circle_{i}{j}",
                BOARD_CIRCLE_DIAMETER_MM / 2 * mm,
                0.001,
                0.0012,
                "circle",
                xy=((i - 1) * BOARD_PITCH_MM * mm, (j - 1) * BOARD_PITCH_MM * mm),
            )
    # the spare female waiting on the material panel, face down (its z up)
    spare = wb.add_body(name="spare_female", pos=[SPARE_XY[0], SPARE_XY[1], PANEL_TOP_Z])
    _add_female_visual(spare, "spare_")

    # male, fixed on the assembly panel; frame at the insulator face centre, z up
    male = wb.add_body(
        name="male", pos=[MALE_XY[0], MALE_XY[1], PANEL_TOP_Z + MALE_FACE_ABOVE_PANEL]
    )
    _cylinder(male, "male_flange", 15.5 * mm, -9 * mm, -6 * mm, "aluminium")
    shell_top = (p.pin_length_mm - 4.0) * mm
    _cylinder(male, "male_shell", 12.5 * mm, -6 * mm, shell_top, "aluminium")
    contact = dict(
        friction=[cfg.friction, 0.005, 0.0001],
        solref=[cfg.contact_timeconst, 1.0],
        solimp=[0.95, 0.99, 0.0002, 0.5, 2.0],
        margin=0.0,
    )
    male.add_geom(
        name="male_insulator",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[8 * mm, 2 * mm, 0],
        pos=[0, 0, -2 * mm],
        material="insulator",
        contype=0,
        conaffinity=1,
        group=3,
        **contact,
    )
    rp = p.pin_diameter_mm / 2 * mm
    wp = PIN_CHAMFER_MM * mm
    spec.add_mesh(name="pin_tip", uservert=_frustum_vertices(rp, rp - wp, wp))
    for k, (x, y) in enumerate(p.pin_positions_mm() * mm):
        shaft = p.pin_length_mm * mm - wp
        male.add_geom(
            name=f"pin{k}",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[rp, (shaft + mm) / 2, 0],
            pos=[x, y, (shaft - mm) / 2],
            material="gold",
            contype=0,
            conaffinity=1,
            **contact,
        )
        male.add_geom(
            name=f"pin{k}_tip",
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname="pin_tip",
            pos=[x, y, shaft],
            material="gold",
            contype=0,
            conaffinity=1,
            **contact,
        )

    # arm, gripper and the held female
    flange = add_ur5e(spec)
    tool = flange.add_body(name="tool", gravcomp=1.0)
    tool.add_geom(
        name="palm",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.035, 0.03, 0.045],
        pos=[0, 0, 0.045],
        material="gripper",
        contype=0,
        conaffinity=0,
        mass=0.9,
    )
    female_top = TOOL_TCP_Z - FEMALE_LENGTH
    for side in (-1, 1) if grasp is None else ():  # fingers closed on the rear body (Ø18 mm)
        tool.add_geom(
            name=f"finger{'LR'[side > 0]}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[0.011, 0.004, 0.0165],
            pos=[0, side * (0.009 + 0.004), female_top - 0.002 + 0.0165],
            material="gripper",
            contype=0,
            conaffinity=0,
            mass=0.05,
        )
    tool.add_site(name="ft", size=[0.003, 0, 0])
    tool.add_site(name="tcp", pos=[0, 0, TOOL_TCP_Z], size=[0.002, 0, 0])
    # female frame: origin at the face centre, z up (away from the face) = tool -z
    female = tool.add_body(
        name="female",
        pos=[0, 0, TOOL_TCP_Z],
        quat=[0, 1, 0, 0],
        gravcomp=1.0,
        mass=0.03,
        inertia=[2e-6, 2e-6, 2e-6],
        explicitinertial=True,
    )
    _add_female_visual(female, "female_")
    ri, ro = p.hole_diameter_mm / 2 * mm, RING_OUTER_MM * mm
    for k in range(RING_SECTORS):
        spec.add_mesh(
            name=f"sector{k}",
            uservert=_sector_vertices(ri, ro, k, HOLE_DEPTH_MM * mm, HOLE_CHAMFER_MM * mm),
        )
    for h, (x, y) in enumerate(p.pin_positions_mm() * mm):
        for k in range(RING_SECTORS):
            female.add_geom(
                name=f"hole{h}_s{k}",
                type=mujoco.mjtGeom.mjGEOM_MESH,
                meshname=f"sector{k}",
                pos=[x, y, 0],
                contype=1,
                conaffinity=0,
                group=3,
                mass=0,
                rgba=[0.2, 0.2, 0.9, 1],
                **contact,
            )
    if grasp is not None:
        grasp(spec, tool, female)
    ring = female.add_body(name="coupling_ring", gravcomp=1.0)
    ring.add_joint(
        name="ring",
        type=mujoco.mjtJoint.mjJNT_HINGE,
        axis=[0, 0, 1],
        armature=1e-4,
        damping=2e-3,
    )
    _cylinder(ring, "ring_body", 11.35 * mm, 9 * mm, 21 * mm, "aluminium").mass = 0.01
    ring.add_geom(  # a notch, so the turn shows in the images
        name="ring_notch",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.6 * mm, 0.6 * mm, 5 * mm],
        pos=[11.35 * mm, 0, 15 * mm],
        material="gripper",
        contype=0,
        conaffinity=0,
        mass=0,
    )
    ring_act = spec.add_actuator(name="ring", target="ring", trntype=mujoco.mjtTrn.mjTRN_JOINT)
    ring_act.set_to_position(kp=0.5, kv=0.01)
    spec.add_sensor(
        name="ring_angle",
        type=mujoco.mjtSensor.mjSENS_JOINTPOS,
        objtype=mujoco.mjtObj.mjOBJ_JOINT,
        objname="ring",
    )
    for kind, name in (
        (mujoco.mjtSensor.mjSENS_FORCE, "ft_force"),
        (mujoco.mjtSensor.mjSENS_TORQUE, "ft_torque"),
    ):
        spec.add_sensor(name=name, type=kind, objtype=mujoco.mjtObj.mjOBJ_SITE, objname="ft")

    # cameras on the end-effector, defined at the commanded TCP orientation (R_TCP)
    tcp_local = np.array([0.0, 0.0, TOOL_TCP_Z])
    target = np.array([0.0, 0.0, -cfg.hover_mm / 2 * mm])  # world offset from the TCP
    up = np.array([0.0, 0.0, 1.0])
    dist, hgt = cfg.camera_distance_mm * mm, cfg.camera_height_mm * mm
    views = {
        "cam_x": (np.array([-dist, 0.0, hgt]), target, up, cfg.fovy_deg),
        "cam_y": (np.array([0.0, -dist, hgt]), target, up, cfg.fovy_deg),
        "cam_top": (
            np.array([0.0, 0.07, 0.08]),
            np.array([0.0, 0.07, -1.0]),
            np.array([1.0, 0, 0]),
            50.0,
        ),
    }
    for name, (pos_w, tgt_w, up_w, fovy) in views.items():
        rot_w = _look_at(pos_w, tgt_w, up_w)
        tool.add_camera(
            name=name,
            pos=(tcp_local + R_TCP.T @ pos_w).tolist(),
            quat=_quat(R_TCP.T @ rot_w),
            fovy=float(fovy),
        )
        tool.add_geom(  # camera housing (visual)
            name=f"{name}_body",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[0.012, 0.012, 0.012],
            pos=(tcp_local + R_TCP.T @ (pos_w * (1 + 0.02 / np.linalg.norm(pos_w)))).tolist(),
            material="gripper",
            contype=0,
            conaffinity=0,
            mass=0.05,
        )
    # the impedance reference: a mocap frame the TCP is pulled to
    ref = wb.add_body(name="tcp_ref", mocap=True, quat=_quat(R_TCP))
    ref.add_site(name="tcp_ref", size=[0.001, 0, 0])
    add_cartesian_impedance(
        spec,
        site="tcp",
        refsite="tcp_ref",
        stiffness=tuple(cfg.cart_stiffness),
        damping=tuple(cfg.cart_damping),
    )
    return spec


class MpccScene:
    """The MPCC twin: build, pose, step, render and read contact force.

    Parameters
    ----------
    config : MpccConfig, optional
        Scene settings (default :class:`MpccConfig`).
    episode : int, optional
        Apply this episode's randomisation (:func:`episode_draw`); default: nominal scene.

    Notes
    -----
    Public state: ``model``, ``data`` (``mujoco.MjModel`` / ``MjData``), ``config``,
    ``draw`` (the applied :class:`EpisodeDraw` or None). Two ways to move:
    :meth:`teleport_tcp` (inverse kinematics, joints set, no dynamics: for imaging) and
    :meth:`command_tcp` / :meth:`step` (moves the Cartesian impedance reference; the physics
    decides where the TCP goes: for insertion). Lengths in metres unless a name says mm.
    """

    def __init__(self, config: MpccConfig | None = None, *, episode: int | None = None):
        cfg = config if config is not None else MpccConfig()
        if not isinstance(cfg, MpccConfig):
            raise ConfigError(f"MpccScene needs an MpccConfig, got {type(cfg).__name__}")
        self.config = cfg
        self.params = cfg.params
        self.model = self._spec().compile()
        self.data = mujoco.MjData(self.model)
        self._ik_data = mujoco.MjData(self.model)
        m = self.model
        self._tcp = m.site("tcp").id
        self._ft = m.site("ft").id
        self._male = m.body("male").id
        self._female = m.body("female").id
        self._spare = m.body("spare_female").id
        self._ref = m.body("tcp_ref").mocapid[0]
        self._ring_act = m.actuator("ring").id
        self._ring_qadr = m.jnt_qposadr[m.joint("ring").id]
        self._cams = {n: m.camera(n).id for n in ("cam_x", "cam_y", "cam_top")}
        # segmentation labels per geom: 1 female (+ its ring), 2 male
        self._labels = np.zeros(m.ngeom, np.uint8)
        fem_bodies = {self._female, m.body("coupling_ring").id}
        for g in range(m.ngeom):
            if m.geom_bodyid[g] in fem_bodies:
                self._labels[g] = LABELS["female"]
            elif m.geom_bodyid[g] == self._male:
                self._labels[g] = LABELS["male"]
        self._female_geoms = np.flatnonzero(
            np.isin(m.geom_bodyid, list(fem_bodies)) & (m.geom_contype > 0)
        )
        self._male_geoms = np.flatnonzero((m.geom_bodyid == self._male) & (m.geom_conaffinity > 0))
        self._nominal = {
            "body_pos": m.body_pos.copy(),
            "body_quat": m.body_quat.copy(),
            "cam_pos": m.cam_pos.copy(),
            "cam_quat": m.cam_quat.copy(),
        }
        self._renderers: dict[tuple[int, int], Any] = {}
        self._tare = np.zeros(6)
        self.draw: EpisodeDraw | None = None
        if episode is not None:
            self.randomise(episode)
        self.teleport_tcp(self.aligned_tcp())

    def _spec(self) -> mujoco.MjSpec:
        """The spec this scene compiles (subclasses may pass a ``grasp`` to the builder)."""
        return _build_spec(self.config)

    # ---- randomisation -------------------------------------------------------------------
    def randomise(self, episode: int) -> EpisodeDraw:
        """Apply ``episode``'s draws to the model (absolute: independent of earlier calls)."""
        d = episode_draw(self.config, episode)
        m, nom = self.model, self._nominal
        key, fill = m.light("key").id, m.light("fill").id
        m.light_dir[key] = d.key_dir
        m.light_diffuse[key] = d.key_diffuse
        m.light_ambient[key] = d.key_ambient
        m.light_pos[fill] = d.fill_pos
        tgt = np.array([MALE_XY[0], 0.0, PANEL_TOP_Z])
        m.light_dir[fill] = (tgt - d.fill_pos) / np.linalg.norm(tgt - d.fill_pos)
        m.light_diffuse[fill] = d.fill_diffuse
        m.vis.headlight.diffuse[:] = d.headlight
        m.vis.headlight.ambient[:] = 0.05
        m.vis.headlight.specular[:] = 0.1
        for name, rgba in d.colours.items():
            m.mat_rgba[m.material(name).id] = rgba
        for name in ("table", "panel"):
            m.mat_texrepeat[m.material(name).id] = d.panel_texrepeat
        m.body_pos[:] = nom["body_pos"]
        m.body_quat[:] = nom["body_quat"]
        m.body_pos[self._male, :2] += np.asarray(d.male_offset_mm) * 1e-3
        m.body_pos[self._spare, :2] += np.asarray(d.spare_xy_mm) * 1e-3
        m.body_quat[self._spare] = [np.cos(d.spare_yaw_rad / 2), 0, 0, np.sin(d.spare_yaw_rad / 2)]
        m.cam_pos[:] = nom["cam_pos"]
        m.cam_quat[:] = nom["cam_quat"]
        for k, cid in enumerate(self._cams.values()):
            m.cam_pos[cid] += np.asarray(d.camera_offsets_mm[k]) * 1e-3
            dq = np.empty(4)
            mujoco.mju_axisAngle2Quat(
                dq,
                _unit(d.camera_rotvecs_deg[k]),
                np.deg2rad(np.linalg.norm(d.camera_rotvecs_deg[k])),
            )
            q = np.empty(4)
            mujoco.mju_mulQuat(q, nom["cam_quat"][cid], dq)
            m.cam_quat[cid] = q
        self.draw = d
        mujoco.mj_forward(m, self.data)
        return d

    # ---- geometry ----------------------------------------------------------------------
    def male_tip_centre(self) -> np.ndarray:
        """World position (3,) [m] of the centre of the male's pin-tip plane."""
        mujoco.mj_kinematics(self.model, self.data)
        return self.data.xpos[self._male] + np.array([0, 0, self.params.pin_length_mm * 1e-3])

    def aligned_tcp(self, hover_mm: float | None = None) -> np.ndarray:
        """TCP position (3,) [m] with the female on the male's axis, ``hover_mm`` above the
        pin tips (default ``config.hover_mm``)."""
        h = self.config.hover_mm if hover_mm is None else float(hover_mm)
        return self.male_tip_centre() + np.array([0, 0, h * 1e-3])

    def tcp_position(self) -> np.ndarray:
        """Actual TCP position (3,) [m] (centre of the female's face)."""
        return self.data.site_xpos[self._tcp].copy()

    def tcp_rotation(self) -> np.ndarray:
        """Actual TCP orientation (3, 3)."""
        return self.data.site_xmat[self._tcp].reshape(3, 3).copy()

    def offset_mm(self) -> np.ndarray:
        """Female face centre minus the male pin-tip centre (3,) [mm], world axes; the
        negative z is the insertion depth of the pins."""
        return (self.data.xpos[self._female] - self.male_tip_centre()) * 1e3

    def board_circle_centres(self) -> np.ndarray:
        """World centres (9, 3) [m] of the calibration circles, row-major over (x, y)."""
        b = self.data.xpos[self.model.body("board").id]
        g = (np.arange(3) - 1) * BOARD_PITCH_MM * 1e-3
        return np.array([[b[0] + gx, b[1] + gy, b[2] + 0.0012] for gx in g for gy in g])

    def spare_female_pose(self) -> tuple[float, float, float]:
        """(x [m], y [m], yaw [rad]) of the spare female on the material panel."""
        x, y = self.data.xpos[self._spare][:2]
        yaw = self.draw.spare_yaw_rad if self.draw is not None else 0.0
        return float(x), float(y), float(yaw)

    # ---- motion ------------------------------------------------------------------------
    def solve_ik(self, pos: Any, mat: Any = None, *, q0: Any = None) -> np.ndarray:
        """Joint angles (6,) that put the TCP at ``pos`` [m] with ``mat`` (default R_TCP),
        iterated from ``q0`` (default: the current joint angles)."""
        mat = R_TCP if mat is None else np.asarray(mat, dtype=float)
        if q0 is None:
            q0 = self.data.qpos[:N_JOINTS].copy()
            if not np.any(q0):
                q0 = Q_HOME
        q0 = np.asarray(q0, dtype=float)
        return solve_ik(self.model, self._ik_data, self._tcp, np.asarray(pos, float), mat, q0)

    def teleport_tcp(self, pos: Any, mat: Any = None, *, q0: Any = None) -> np.ndarray:
        """Put the arm at rest with the TCP at ``pos`` [m] (IK from ``q0``, default the
        current joints; no dynamics); the impedance reference goes there too and the wrist
        F/T is tared. Returns the joint angles."""
        mat = R_TCP if mat is None else np.asarray(mat, dtype=float)
        q = self.solve_ik(pos, mat, q0=q0)
        d = self.data
        d.qpos[:N_JOINTS] = q
        d.qvel[:] = 0.0
        d.qacc_warmstart[:] = 0.0
        d.mocap_pos[self._ref] = pos
        d.mocap_quat[self._ref] = _quat(mat)
        mujoco.mj_forward(self.model, d)
        self._tare = self._raw_wrench()
        return q

    def command_tcp(self, pos: Any) -> None:
        """Move the Cartesian impedance reference to ``pos`` [m]; :meth:`step` follows it."""
        self.data.mocap_pos[self._ref] = np.asarray(pos, dtype=float)

    def command_tcp_mm(self, delta_mm: Any) -> None:
        """Shift the impedance reference by ``delta_mm`` (3,) [mm]."""
        d = np.zeros(3)
        v = np.asarray(delta_mm, dtype=float).ravel()
        d[: len(v)] = v
        self.data.mocap_pos[self._ref] += d * 1e-3

    def commanded_tcp(self) -> np.ndarray:
        return self.data.mocap_pos[self._ref].copy()

    def sim_time(self) -> float:
        """Simulated time [s] since the scene was built."""
        return float(self.data.time)

    def step(self, seconds: float) -> None:
        """Integrate the physics for ``seconds`` (rounded to whole steps, at least one)."""
        n = max(1, int(round(seconds / self.model.opt.timestep)))
        mujoco.mj_step(self.model, self.data, nstep=n)

    def command_ring(self, angle_rad: float) -> None:
        """Target angle of the coupling ring's position servo [rad]."""
        self.data.ctrl[self._ring_act] = float(angle_rad)

    def ring_angle(self) -> float:
        return float(self.data.qpos[self._ring_qadr])

    # ---- forces ------------------------------------------------------------------------
    def contact_force(self) -> np.ndarray:
        """Total force (3,) [N], world axes, that the male exerts on the held female."""
        m, d = self.model, self.data
        total = np.zeros(3)
        f6 = np.zeros(6)
        fem, male = self._female_geoms, self._male_geoms
        for i in range(d.ncon):
            c = d.contact[i]
            if c.geom1 in fem and c.geom2 in male:
                sign = -1.0  # the force acts from geom1 on geom2 along the normal
            elif c.geom2 in fem and c.geom1 in male:
                sign = 1.0
            else:
                continue
            mujoco.mj_contactForce(m, d, i, f6)
            total += sign * (c.frame.reshape(3, 3).T @ f6[:3])
        return total

    def _raw_wrench(self) -> np.ndarray:
        m, d = self.model, self.data
        a_f = m.sensor_adr[m.sensor("ft_force").id]
        a_t = m.sensor_adr[m.sensor("ft_torque").id]
        rot = d.site_xmat[self._ft].reshape(3, 3)
        # MuJoCo's sensor gives what the flange exerts on the tool; the environment's
        # wrench on the tool (plus gravity, removed by the tare) is its opposite
        return -np.concatenate(
            [rot @ d.sensordata[a_f : a_f + 3], rot @ d.sensordata[a_t : a_t + 3]]
        )

    def wrench(self) -> np.ndarray:
        """Wrist F/T (6,): force [N] and torque [N·m] on the tool, world axes, tared at the
        last :meth:`teleport_tcp` (pressing down reads Fz > 0)."""
        return self._raw_wrench() - self._tare

    # ---- rendering ---------------------------------------------------------------------
    def _renderer(self, height: int, width: int):
        key = (int(height), int(width))
        r = self._renderers.get(key)
        if r is None:
            try:
                r = mujoco.Renderer(self.model, key[0], key[1])
            except Exception as exc:
                raise ConfigError(
                    f"MuJoCo offscreen rendering is not available ({exc}); on a machine "
                    "without a display set MUJOCO_GL=egl before importing mujoco "
                    "(assemblykit.sim.mpcc.ensure_offscreen_gl())"
                ) from None
            self._renderers[key] = r
        return r

    def render(
        self,
        camera: str,
        *,
        height: int | None = None,
        width: int | None = None,
        segmentation: bool = True,
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """RGB (H, W, 3) uint8 of ``camera`` and, with ``segmentation``, its label mask
        (H, W) uint8 (0 background, 1 female, 2 male)."""
        if camera not in self._cams:
            raise ConfigError(f"unknown camera {camera!r}; cameras: {sorted(self._cams)}")
        r = self._renderer(height or self.config.height, width or self.config.width)
        r.update_scene(self.data, camera=camera)
        rgb = r.render().copy()
        mask = None
        if segmentation:
            r.enable_segmentation_rendering()
            try:
                seg = r.render()
            finally:
                r.disable_segmentation_rendering()
            is_geom = seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)
            mask = np.where(is_geom, self._labels[np.clip(seg[..., 0], 0, None)], 0).astype(
                np.uint8
            )
        return rgb, mask

    def render_pair(
        self,
        cameras: tuple[str, ...] = CAMERAS,
        *,
        height: int | None = None,
        width: int | None = None,
        segmentation: bool = True,
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Images of ``cameras``: RGB (k, H, W, 3) uint8 and masks (k, H, W) uint8 or None."""
        out = [
            self.render(c, height=height, width=width, segmentation=segmentation) for c in cameras
        ]
        rgb = np.stack([o[0] for o in out])
        masks = np.stack([o[1] for o in out]) if segmentation else None
        return rgb, masks

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()

    def __enter__(self) -> MpccScene:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def _unit(v: Any) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    n = np.linalg.norm(v)
    return v / n if n > 0 else np.array([1.0, 0.0, 0.0])


# ---- data collection ----------------------------------------------------------------------


def image_layout(config: MpccConfig) -> list[str]:
    """Names of the ``images`` channels of an mpcc Dataset."""
    names = [f"{pose}_{cam}_{c}" for pose in ("ref", "dev") for cam in CAMERAS for c in "RGB"]
    if config.masks:
        names += [f"{pose}_{cam}_mask" for pose in ("ref", "dev") for cam in CAMERAS]
    return names


_SCENE_CACHE: dict[str, MpccScene] = {}


def _scene_for(cfg: MpccConfig) -> MpccScene:
    """One compiled scene per worker process and config (re-randomised per episode)."""
    key = json.dumps(cfg.to_dict(), sort_keys=True)
    if key not in _SCENE_CACHE:
        for s in _SCENE_CACHE.values():
            s.close()
        _SCENE_CACHE.clear()
        _SCENE_CACHE[key] = MpccScene(cfg)
    return _SCENE_CACHE[key]


def _chw(rgb: np.ndarray) -> np.ndarray:
    return np.transpose(rgb, (0, 3, 1, 2)).reshape(-1, rgb.shape[1], rgb.shape[2])


def mpcc_episode(params: dict[str, Any]):
    """One episode as a Dataset of ``samples_per_episode`` samples (picklable for workers).

    ``params``: ``config`` (a :meth:`MpccConfig.to_dict`) and ``index`` (the episode).
    """
    from assemblykit.data import Dataset

    cfg = MpccConfig.from_dict(params["config"])
    i = int(params["index"])
    scene = _scene_for(cfg)
    scene.randomise(i)
    noise = np.random.default_rng(np.random.SeedSequence([cfg.seed, i, 2]))
    need_mask = cfg.masks or cfg.remove_background

    def shoot(pos: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        # IK from one fixed posture: the pose (to the last bit) does not depend on what the
        # process rendered before, so a resumed run writes what a fresh one would
        scene.teleport_tcp(pos, q0=Q_HOME)
        rgb, masks = scene.render_pair(segmentation=need_mask)
        if cfg.pixel_noise > 0:
            rgb = np.clip(rgb + noise.normal(0, cfg.pixel_noise, rgb.shape), 0, 255).astype(
                np.uint8
            )
        if cfg.remove_background:
            rgb = rgb * (masks > 0)[..., None].astype(np.uint8)
        return _chw(rgb), masks

    ref = scene.aligned_tcp()
    ref_img, ref_mask = shoot(ref)
    offs = deviation_offsets(cfg, i)
    S, H, W = cfg.samples_per_episode, cfg.height, cfg.width
    images = np.empty((S, 16 if cfg.masks else 12, H, W), np.uint8)
    for k, (dx, dy) in enumerate(offs):
        img, mask = shoot(ref + np.array([dx, dy, 0.0]) * 1e-3)
        images[k, :6] = ref_img
        images[k, 6:12] = img
        if cfg.masks:
            images[k, 12:14] = ref_mask
            images[k, 14:16] = mask
    return Dataset(
        X=np.zeros((S, 1, 1), np.float32),
        targets=scale_offsets(offs, cfg.max_offset_mm).astype(np.float32),
        target_names=("dx", "dy"),
        target_units=("1", "1"),
        images=images,
        groups=np.full(S, i, np.int64),
        channel_names=("none",),
        channel_units=("",),
        meta=_meta(cfg),
    )


def episode_params(config: MpccConfig) -> tuple[list[dict[str, Any]], list[str]]:
    """Per-episode ``params`` for :func:`mpcc_episode` and their resume keys."""
    cd = config.to_dict()
    params = [{"config": cd, "index": i} for i in range(config.n_episodes)]
    keys = [f"seed{config.seed}-ep{i:05d}" for i in range(config.n_episodes)]
    return params, keys


def _meta(cfg: MpccConfig) -> dict[str, Any]:
    p = cfg.params
    g = (np.arange(3) - 1) * BOARD_PITCH_MM
    return {
        "task": "mpcc-alignment",
        "seed_paper": "003",
        "scene": "mpcc",
        "config": cfg.to_dict(),
        "connector": dataclasses.asdict(p) | {"clearance_mm": p.clearance_mm},
        "image_layout": image_layout(cfg),
        "mask_labels": dict(LABELS),
        "masks": (
            "images[:, 12:16] are segmentation labels (0 background, 1 female, 2 male) of "
            "[ref cam_x, ref cam_y, dev cam_x, dev cam_y]"
            if cfg.masks
            else "not stored (config.masks = false)"
        ),
        "background_removed": cfg.remove_background,
        "targets": (
            "(dx, dy) = deviation pose minus aligned pose along the robot's x, y, scaled to "
            "[0, 1]; the move that aligns is -d"
        ),
        "target_scale": {
            "max_offset_mm": cfg.max_offset_mm,
            "formula": f"t = (d_mm + {cfg.max_offset_mm:g}) / {2 * cfg.max_offset_mm:g}",
            "inverse": "assemblykit.sim.mpcc.offsets_mm(ds)",
        },
        "raw_offsets_mm": "assemblykit.sim.mpcc.deviation_offsets(MpccConfig.from_dict(meta['config']))",
        "X": "placeholder zeros (n, 1, 1): the Dataset container requires X; the data are images",
        "groups": "episode index (one reference pair and one randomisation draw per episode)",
        "split": "7:2:1 = assemblykit.data.train_val_test_split(len(ds), (7, 2, 1), groups=ds.groups)",
        "cameras": {
            "cam_x": "on the end-effector, looking along robot +x; image right = -y, up = +z",
            "cam_y": "on the end-effector, looking along robot +y; image right = +x, up = +z",
        },
        "board_circles_mm": {
            "pitch": BOARD_PITCH_MM,
            "diameter": BOARD_CIRCLE_DIAMETER_MM,
            "nominal_centres_xy": [
                [BOARD_XY[0] * 1e3 + gx, BOARD_XY[1] * 1e3 + gy] for gx in g for gy in g
            ],
            "z": (PANEL_TOP_Z + 0.0012) * 1e3,
        },
        "yaw_markers_mm": {k: list(v) for k, v in YAW_MARKERS.items()},
        "episode_draws": "assemblykit.sim.mpcc.episode_draw(config, episode)",
    }


def _template(cfg: MpccConfig):
    from assemblykit.data import Dataset

    H, W = cfg.height, cfg.width
    return Dataset(
        X=np.zeros((0, 1, 1), np.float32),
        targets=np.zeros((0, 2), np.float32),
        target_names=("dx", "dy"),
        target_units=("1", "1"),
        images=np.zeros((0, 16 if cfg.masks else 12, H, W), np.uint8),
        groups=np.zeros(0, np.int64),
        channel_names=("none",),
        channel_units=("",),
        meta=_meta(cfg),
    )


def _file_state(path: Path) -> tuple[dict[str, Any], int]:
    """(config, samples) of a finished file or an unfinished recording's ``.partial``
    folder, read from its headers only."""
    from assemblykit.data._store import recorded_state

    meta, n = recorded_state(path)
    return dict(meta.get("config") or {}), n


def _collect(
    cfg_dict: dict[str, Any],
    out: str | None,
    workers: int,
    ray_address: str | None,
    progress: bool,
    limit: int | None,
):
    """The recording loop (runs in a spawned process that may render)."""
    from assemblykit.sim.record import run_episodes

    cfg = MpccConfig.from_dict(cfg_dict)
    params, keys = episode_params(cfg)
    if limit is not None:
        params, keys = params[:limit], keys[:limit]
    results = run_episodes(
        mpcc_episode,
        params,
        out=out,
        template=_template(cfg) if out is not None else None,
        keys=keys,
        workers=workers,
        ray_address=ray_address,
        progress=progress,
        description="mpcc",
        keep_results=out is None,
    )
    return results if out is None else None


@SCENES.register("mpcc", seed=3, kind="connector-vision")
def simulate_mpcc(
    config: MpccConfig | None = None,
    out: str | Path | None = None,
    *,
    workers: int = 1,
    ray_address: str | None = None,
    progress: bool = True,
    limit: int | None = None,
    verbose: bool = True,
):
    """Collect the reference / deviation image pairs of seed 003 §4.3.1.

    Parameters
    ----------
    config : MpccConfig, optional
        Default :class:`MpccConfig` (600 episodes x 20 = 12,000 samples).
    out : path, optional
        HDF5 file, written through :class:`~assemblykit.data.DatasetWriter` episode by
        episode and resumable (finished episodes are skipped when the run is repeated).
    workers : int, default 1
        Rendering processes. Rendering always happens in spawned processes (one for
        ``workers=1``) started with ``MUJOCO_GL=egl`` when there is no display, so this
        process never holds a GL context (see the module docstring).
    ray_address : str, optional
        Run the episodes on a Ray cluster (its workers need ``MUJOCO_GL=egl`` in their
        environment when they have no display).
    progress : bool, default True
    limit : int, optional
        Record only the first ``limit`` episodes (a chunk of a long run; call again
        without it to complete the file).
    verbose : bool, default True
        Print the samples and frames rendered per second.

    Returns
    -------
    Dataset
        ``meta["wall_seconds"]`` and ``meta["frames_per_second"]`` (RGB + segmentation
        renders of this call per wall-clock second) describe the run.
    """
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from assemblykit.data import Dataset, load_dataset

    cfg = config if config is not None else MpccConfig()
    if not isinstance(cfg, MpccConfig):
        raise ConfigError(f"simulate_mpcc: config must be an MpccConfig, got {type(cfg).__name__}")
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, int) or limit < 1):
        raise ConfigError(f"simulate_mpcc: limit must be an int >= 1, got {limit!r}")
    out_path = Path(out) if out is not None else None
    before = 0
    if out_path is not None:
        for p in (out_path.with_name(out_path.name + ".partial"), out_path):
            if p.exists():
                old, before = _file_state(p)
                now = cfg.to_dict()
                diff = sorted(k for k in set(old) | set(now) if old.get(k) != now.get(k))
                if diff:
                    raise ConfigError(
                        f"{p}: written with another config (differs in {diff}); "
                        "delete it to start again"
                    )
                break
    ensure_offscreen_gl()  # inherited by the spawned processes
    t0 = time.perf_counter()
    ctx = multiprocessing.get_context("spawn")
    args = (
        cfg.to_dict(),
        str(out_path) if out_path else None,
        workers,
        ray_address,
        progress,
        limit,
    )
    n_eps = min(limit or cfg.n_episodes, cfg.n_episodes)
    todo = n_eps - before // cfg.samples_per_episode  # episodes are appended in order
    if ray_address is not None or (workers > 1 and todo > 1):
        results = _collect(*args)  # the workers render, this process does not
    else:
        with ProcessPoolExecutor(1, mp_context=ctx) as ex:
            results = ex.submit(_collect, *args).result()
    wall = time.perf_counter() - t0
    if out_path is not None:
        ds = load_dataset(out_path)
    else:
        ds = Dataset.concat(results)
        ds.meta = _meta(cfg)
    new = len(ds) - before
    renders_per_pose = 4 if (cfg.masks or cfg.remove_background) else 2
    n_new_eps = new // cfg.samples_per_episode
    frames = renders_per_pose * (new + n_new_eps)
    ds.meta.update(
        wall_seconds=wall,
        frames_rendered=frames,
        frames_per_second=frames / wall if wall > 0 else float("inf"),
        workers=workers,
    )
    if verbose:
        print(
            f"mpcc: {len(ds)} samples ({new} new) of {cfg.height}x{cfg.width} in {wall:.1f} s "
            f"wall = {ds.meta['frames_per_second']:.1f} frames/s incl. process start "
            f"({workers} worker(s))"
        )
    return ds


# ---- figure -------------------------------------------------------------------------------


def plot_mpcc_samples(ds: Any, path: str | Path, *, n: int = 4) -> Path:
    """PNG: for ``n`` samples the reference and deviation images of both cameras (and the
    masks when stored), titled with the deviation in mm."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    n = min(n, len(ds))
    has_mask = ds.images.shape[1] >= 16
    cols = 6 if has_mask else 4
    fig, axes = plt.subplots(n, cols, figsize=(2.0 * cols, 2.1 * n), squeeze=False)
    d = offsets_mm(ds)
    # one sample from each of the first n episodes (groups), else the first n samples
    _, first = np.unique(ds.groups, return_index=True) if ds.groups is not None else (None, [])
    rows = list(np.sort(first)[:n]) if len(first) >= n else list(range(n))
    titles = ["ref cam_x", "ref cam_y", "dev cam_x", "dev cam_y", "dev mask x", "dev mask y"]
    for r, i in enumerate(rows):
        im = ds.images[i]
        for c in range(4):
            axes[r, c].imshow(np.transpose(im[3 * c : 3 * c + 3], (1, 2, 0)))
        if has_mask:
            for c in range(2):
                axes[r, 4 + c].imshow(im[14 + c], vmin=0, vmax=2, cmap="viridis")
        for c in range(cols):
            axes[r, c].set_xticks([])
            axes[r, c].set_yticks([])
            if r == 0:
                axes[r, c].set_title(titles[c], fontsize=8)
        axes[r, 0].set_ylabel(f"dx {d[i, 0]:+.2f}\ndy {d[i, 1]:+.2f} mm", fontsize=8)
    fig.suptitle("MPCC twin: reference vs deviation pairs (seed 003 §4.3.1)", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

"""CAEC twin: the MPCC scene with tactile fingers and a compliant grasp (seed 002).

Scene
-----
:class:`CaecScene` is :class:`~assemblykit.sim.mpcc.MpccScene` (same builder, arm,
impedance, male, cameras, randomisation, rendering) with the ``seed002`` connector (Ø2 mm
holes, Ø1.8 mm probes, 0.1 mm radial clearance; measured capture radius: a descent
0.6 mm off the axis mates, 0.7 mm off is blocked, in every direction) and the
rigid grasp replaced (the ``grasp`` hook of :func:`assemblykit.sim.mpcc._build_spec`):

- **Fingers**: two bodies on slide joints along the tool's y axis, coupled by an equality
  (both move alike, as the 2F-85 linkage) and each pushed by a force actuator at the grip
  force (``grip_force_n``, nominal 5 N, validated 5-10 N, seed 002 §3.1.2). Finger ``L``
  is at world +y, ``R`` at world -y (at the commanded orientation).
- **Taxel pads**: each finger's inner face carries 4 x 4 spheres (r = 1.2 mm, pitch 4 mm,
  XELA-like) that collide only with two flats on the female's rear body (a box, the
  3D-printed kit's adapter of seed 002 Fig. 4). Each taxel is its own contact, with the
  soft-contact compliance of ``pad_timeconst`` (about 0.15 mm under the nominal grip), so
  a tilt or a load spreads over the taxels as a pressure map instead of the four corner
  contacts a box-on-box pad gives. Reading (:meth:`CaecScene.taxels`): the force the
  female exerts on each taxel, (2, 4, 4, 3) N, in the pad frame: x, y shear along the pad
  (y toward the flange, row 0 is the top row), z normal into the pad. The pads face each
  other (pad x = tool x on R, -tool x on L).
- **Grasp: friction-held.** The female hangs on six joints (3 slides, 3 hinges about the
  grip centre, 31.5 mm above the face) without springs and without gravity compensation:
  its weight and every contact load pass through the taxel contacts' friction (pad
  friction 1.0) and normal forces alone, so the tactile map is the contact wrench, and
  the female slips or rotates in the grasp exactly where the friction cone is exceeded
  (the "in-grasp rotations from incidental collisions" of seed 002 §3.1.2, §5). Chosen
  over a 6-DoF spring attachment because a spring would carry steady loads itself and
  hide them from the taxels. MuJoCo's no-slip solver (``noslip_iterations``) removes
  the creep of soft friction; a residual torsional creep of about 0.05°/s remains under a
  held 2° tilt (measured). The tool's gravity compensation includes the female (the
  robot's payload setting), so the weight loads the pads (about -0.15 N y shear per pad)
  but does not sag the TCP.

Poses: the **TCP** is the centre of the female's face, TCP frame z into the face (down at
the commanded orientation ``R_TCP``). The **target** pose is on the male's axis with the
probes ``engage_mm`` (0.5 mm) in the holes. Deviations are ``[dx, dy, dz]`` mm (world
axes) and ``[rx, ry, rz]`` deg, the rotation vector of ``R_target^T R_cur`` (target TCP
axes: world x, -y, -z). The impedance reference is a mocap frame (position and
quaternion), so orientation is commanded too.

CaecScene API (added to or changed from MpccScene; lengths in m unless named mm)
-------------------------------------------------------------------------------------
- ``CaecScene(config=None, *, episode=None)``; ``randomise(episode)`` (mpcc's visual,
  male and camera draws, then ``reset_grasp()``); ``reset_grasp(settle_s=GRASP_SETTLE_S)``
  (reset the physics, arm ``hover_mm`` above the aligned pose, female nominal in the grasp,
  grip settled; deterministic).
- ``target_pose() -> (pos (3,), R (3, 3))``; ``tcp_pose()`` the actual face pose (in-grasp
  offset included); ``tool_pose()`` the tool's nominal TCP (where the face is at zero
  in-grasp offset); ``deviation() -> (6,)`` mm / deg as above.
- ``command_pose(pos, R=None)`` moves the impedance reference = the tool's nominal TCP;
  ``commanded_pose() -> (pos, R)``; ``tool_pose_for(pos, R)`` the tool pose that puts the
  face at ``(pos, R)`` with the current in-grasp offset; ``teleport_pose(pos, R)`` does
  that kinematically (IK from the home posture; ``teleport_tcp`` moves the tool instead).
- ``step(seconds)``; ``sim_time()`` (a method, as mpcc); ``sample_taxels(seconds) ->
  (n, 2, 4, 4, 3)`` steps and samples the taxels at 125 Hz.
- ``taxels() -> (2, 4, 4, 3)`` noise-free N; ``grip_force() -> float`` N (mean finger
  actuator force); ``set_grip_force(N)``; ``grasp_offset() -> (6,)`` the in-grasp joints
  (mm, deg; female frame x = tool x, z = connector axis toward the flange);
  ``set_grasp_offset(offset6)``.
- ``contact_force() -> (3,)`` N the male exerts on the female (world axes);
  ``wrench() -> (6,)`` wrist F/T (mpcc's, tared at each teleport);
  ``insertion_depth_mm()`` (face below the probe tips, negative above); ``mated()``
  (deeper than ``MATE_DEPTH_MM`` = 1 mm, past both lead-ins: only possible when aligned).
- ``camera_channels(size=None) -> (6, H, W) uint8`` [cam_x RGB, cam_y RGB];
  ``observation(filtered_taxels, size=None) -> (9, H, W)`` cameras + tactile image;
  :func:`stack_observation(ref9, cur9) -> (18, H, W)` in the dataset's channel order;
  ``render``, ``render_pair``, ``close`` as mpcc. Helpers: :func:`rotvec_deg` (matrix ->
  rotation vector in deg) and :func:`rotmat_deg` (its inverse); a servo correcting a
  deviation ``d`` does ``p -= d[:3] * 1e-3; R = R @ rotmat_deg(-d[3:])``.

Data (seed 002 §4.2)
--------------------
One episode = one randomisation draw and one alignment sequence (:func:`caec_draw`):
the **reference** observation at the target pose (nominal grasp, at rest); then an
incidental collision shifts the female in the grasp (``grasp_kick_*``), the robot
approaches the start disturbance (position error of norm uniform in 0-2.5 mm, rotations
uniform in ±3° about roll, pitch, yaw) from ``approach_mm`` above, and a simulated servo
steps toward the target, removing a fixed fraction of the true deviation per step (with
noise) so that ``servo_final_fraction`` of it remains at the last sample; it never
commands more than ``press_mm`` below the target, so where the geometry blocks the
probes the female rests on them with a light force (measured: |F| 0-1.8 N, median
0.13 N, 58 % of samples in contact, over 20 episodes x 20 samples). Each step ramps
the reference for ``move_s`` and holds it for ``settle_s`` while the taxels are sampled
at 125 Hz, noised by :class:`~assemblykit.sim.tactile.TaxelNoise` and filtered by
:class:`~assemblykit.sim.tactile.TaxelKalman` (one filter over the whole episode). The
physics runs throughout, so probe contacts can make the female slip in the grasp.

- ``images`` (n, 18, H, W) uint8: ``[ref cam_x RGB, ref cam_y RGB, cur cam_x RGB, cur
  cam_y RGB, ref tactile RGB, cur tactile RGB]`` (``meta["image_layout"]``); tactile =
  :func:`~assemblykit.sim.tactile.tactile_image` of the Kalman-filtered taxels, H x H.
- ``X`` (n, 192, tactile_window) float32: the raw (noisy) taxel series ending at the
  observation, ``"ref/..."`` then ``"cur/..."`` channels, N, ``sample_rate`` 125.
- ``targets`` (n, 6) float32 ``dx dy dz rx ry rz`` [mm, deg]: current minus target.
- ``groups`` episode index (samples consecutive, in time order); ``meta["caec"]`` the
  config. Collection renders in spawned processes (see :mod:`assemblykit.sim.mpcc`).
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import mujoco
import numpy as np

from assemblykit.errors import ConfigError
from assemblykit.registry import SCENES
from assemblykit.sim import mpcc as _mpcc
from assemblykit.sim.mpcc import (
    CAMERAS,
    R_TCP,
    TOOL_TCP_Z,
    MpccConfig,
    MpccScene,
    _build_spec,
    _chw,
    _integer,
    _number,
    _quat,
    ensure_offscreen_gl,
)

__all__ = [
    "FINGERS",
    "MATE_DEPTH_MM",
    "TAXEL_PITCH_MM",
    "CaecConfig",
    "CaecDraw",
    "CaecScene",
    "caec_draw",
    "caec_episode",
    "episode_params",
    "image_layout",
    "plot_caec_samples",
    "rotmat_deg",
    "rotvec_deg",
    "simulate_caec",
    "stack_observation",
]

#: Finger names, finger-major as the taxel arrays: L at world +y, R at world -y.
FINGERS = ("L", "R")
TAXEL_PITCH_MM = 4.0
TAXEL_RADIUS_MM = 1.2
TAXEL_RATE_HZ = 125.0
#: Physics time the grasp settles after a reset [s]. Under MuJoCo 4.1 the part still shifts
#: its weight between the pads after 0.15 s (the old default): at the nominal 5 N grip the
#: pads' y shear read -0.31 / +0.02 N against -0.147 N each (half the weight), -0.18 / -0.12
#: at 0.3 s, and -0.15 / -0.14 from 0.45-0.6 s on (10 N: the same by 0.6 s). The pads'
#: x tangential preload from the closing motion relaxes more slowly (0.19 N at 0.15 s,
#: 0.13 at 0.6 s, 0.07 at 1.2 s) and is left to relax during the approach.
GRASP_SETTLE_S = 0.6
APPROACH_S = 0.3  # descent from approach_mm above to the first commanded pose [s]
#: Grip centre (middle of the flats on the female's rear body), mm from the face.
GRIP_CENTRE_MM = 31.5
GRIP_HALF_WIDTH_MM = 9.0  # the flats are 18 mm apart (the rear body's diameter)
_FLIP = np.diag([1.0, -1.0, -1.0])  # female frame (z up) <-> TCP frame (z down)
GRASP_JOINTS = ("grasp_x", "grasp_y", "grasp_z", "grasp_rx", "grasp_ry", "grasp_rz")


def rotvec_deg(R: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) [deg] of a rotation matrix."""
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).ravel())
    if q[0] < 0:
        q = -q
    s = np.linalg.norm(q[1:])
    if s < 1e-12:
        return np.zeros(3)
    return np.rad2deg(2.0 * np.arctan2(s, q[0]) * q[1:] / s)


def rotmat_deg(rotvec_deg_: Any) -> np.ndarray:
    """Rotation matrix of a rotation vector (3,) [deg] (inverse of :func:`rotvec_deg`)."""
    v = np.deg2rad(np.asarray(rotvec_deg_, dtype=float))
    a = np.linalg.norm(v)
    if a < 1e-15:
        return np.eye(3)
    q = np.empty(4)
    mujoco.mju_axisAngle2Quat(q, v / a, a)
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, q)
    return R.reshape(3, 3)


# ---- config -----------------------------------------------------------------------------


@dataclasses.dataclass
class CaecConfig(MpccConfig):
    """CAEC visuo-tactile data collection (seed 002 §3.1, §4.2); lengths in mm.

    Every :class:`~assemblykit.sim.mpcc.MpccConfig` field applies (scene, cameras,
    randomisation, impedance; ``max_offset_mm`` and ``hover_mm`` are not used here), with
    these defaults changed and these added:

    Parameters
    ----------
    connector : str, default "seed002"
        YP21-3-like: Ø2 mm holes, Ø1.8 mm probes (seed 002 §1).
    n_episodes, samples_per_episode : int, default 1000, 20
        1000 x 20 = the paper's 20,000 samples (seed 002 §4.2).
    cart_stiffness, cart_damping : list of 6 float
        Softer along z than mpcc (1500 N/m) so a blocked press stays light.
    grip_force_n : float, default 5.0
        Force of each finger's actuator [N]; seed 002 §3.1.2 holds it in 5-10 N.
    pad_friction : float, default 1.0
        Coulomb friction of the taxel pads (elastomer) on the female's grip flats.
    pad_timeconst : float, default 0.004
        ``solref`` time constant of the taxel contacts [s]: sets the pad's normal
        compliance (about 0.15 mm under the nominal grip).
    noslip_iterations : int, default 10
        MuJoCo's no-slip solver passes: without them soft friction creeps and a held
        load drifts through the grasp; with them the female slips only where the
        friction cone is exceeded.
    tactile_window : int, default 16
        Raw taxel samples at 125 Hz stored per sample in ``X`` (128 ms).
    max_position_mm, max_rotation_deg : float, default 2.5, 3.0
        Start disturbance: position error of norm uniform in [0, max] in a uniform
        direction, rotation uniform in ±max about each of roll, pitch, yaw (§4.2).
    grasp_kick_mm, grasp_kick_deg : float, default 0.3, 1.0
        In-grasp offset from an incidental collision, applied after the reference:
        uniform ±mm along the pad plane (x, z) and ±deg about each axis.
    engage_mm : float, default 0.5
        The target pose: aligned, the probes ``engage_mm`` into the holes.
    press_mm : float, default 0.5
        The servo never commands the TCP lower than this below the target, so a blocked
        female rests on the probes with a light force (about 1.5 N at 1500 N/m).
    approach_mm : float, default 3.0
        Each episode starts this far above its first commanded pose.
    servo_final_fraction : float, default 0.1
        The simulated servo shrinks the true deviation by a constant factor per sample so
        that this fraction of the start deviation remains at the last sample.
    servo_noise_mm, servo_noise_deg : float, default 0.05, 0.05
        Std of the servo's per-step error (an imperfect estimate).
    move_s, settle_s : float, default 0.064, 0.064
        Time per servo step to ramp the reference to the next pose, then to hold it.
    taxel_noise_std_n, taxel_impulse_prob, taxel_impulse_n : float
        :class:`~assemblykit.sim.tactile.TaxelNoise` (0.02 N, 1 %, 1 N).
    kalman_process_std_n, kalman_measurement_std_n : float
        :class:`~assemblykit.sim.tactile.TaxelKalman` (0.05 N, 0.02 N).
    """

    config_type: ClassVar[str] = "caec"

    connector: str = "seed002"
    n_episodes: int = 1000
    samples_per_episode: int = 20
    cart_stiffness: list[float] = dataclasses.field(
        default_factory=lambda: [3000.0, 3000.0, 1500.0, 150.0, 150.0, 150.0]
    )
    cart_damping: list[float] = dataclasses.field(
        default_factory=lambda: [250.0, 250.0, 100.0, 3.0, 3.0, 3.0]
    )
    grip_force_n: float = 5.0
    pad_friction: float = 1.0
    pad_timeconst: float = 0.004
    noslip_iterations: int = 10
    tactile_window: int = 16
    max_position_mm: float = 2.5
    max_rotation_deg: float = 3.0
    grasp_kick_mm: float = 0.3
    grasp_kick_deg: float = 1.0
    engage_mm: float = 0.5
    press_mm: float = 0.5
    approach_mm: float = 3.0
    servo_final_fraction: float = 0.1
    servo_noise_mm: float = 0.05
    servo_noise_deg: float = 0.05
    move_s: float = 0.064
    settle_s: float = 0.064
    taxel_noise_std_n: float = 0.02
    taxel_impulse_prob: float = 0.01
    taxel_impulse_n: float = 1.0
    kalman_process_std_n: float = 0.05
    kalman_measurement_std_n: float = 0.02

    def __post_init__(self) -> None:
        super().__post_init__()
        o = "CaecConfig"
        if self.masks:
            raise ConfigError(
                f"{o}.masks: caec datasets store no mask channels (use remove_background)"
            )
        if self.height != self.width:
            raise ConfigError(
                f"{o}: height and width must be equal (the tactile image is square), "
                f"got {self.height} x {self.width}"
            )
        g = _number(o, "grip_force_n", self.grip_force_n)
        if not 5.0 <= g <= 10.0:
            raise ConfigError(f"{o}.grip_force_n must be in [5, 10] N (seed 002 §3.1.2), got {g}")
        self.grip_force_n = g
        for name in ("pad_friction", "max_position_mm", "max_rotation_deg", "move_s", "settle_s"):
            setattr(self, name, _number(o, name, getattr(self, name)))
        for name in (
            "grasp_kick_mm",
            "grasp_kick_deg",
            "engage_mm",
            "press_mm",
            "approach_mm",
            "servo_noise_mm",
            "servo_noise_deg",
            "taxel_noise_std_n",
            "taxel_impulse_n",
        ):
            setattr(self, name, _number(o, name, getattr(self, name), strict=False))
        self.pad_timeconst = _number(o, "pad_timeconst", self.pad_timeconst)
        if self.pad_timeconst < 2 * self.timestep:
            raise ConfigError(
                f"{o}.pad_timeconst must be >= 2 * timestep, got {self.pad_timeconst}"
            )
        for name in ("kalman_process_std_n", "kalman_measurement_std_n"):
            setattr(self, name, _number(o, name, getattr(self, name)))
        p = _number(o, "taxel_impulse_prob", self.taxel_impulse_prob, strict=False)
        f = _number(o, "servo_final_fraction", self.servo_final_fraction)
        if p > 1 or f > 1:
            raise ConfigError(
                f"{o}.taxel_impulse_prob and servo_final_fraction must be <= 1, got {p}, {f}"
            )
        self.taxel_impulse_prob, self.servo_final_fraction = p, f
        self.noslip_iterations = _integer(o, "noslip_iterations", self.noslip_iterations, 0)
        self.tactile_window = _integer(o, "tactile_window", self.tactile_window, 1)

    @property
    def n_taxel_ticks_per_step(self) -> int:
        """125 Hz taxel samples per servo step (move + settle)."""
        return max(1, int(round((self.move_s + self.settle_s) * TAXEL_RATE_HZ)))

    @classmethod
    def quick(cls, **overrides: Any) -> CaecConfig:
        """A small run: 4 episodes x 8 samples at 64 x 64."""
        kw: dict[str, Any] = dict(n_episodes=4, samples_per_episode=8, height=64, width=64)
        kw.update(overrides)
        return cls(**kw)


# ---- scene ------------------------------------------------------------------------------

_PAD_SOLIMP = [0.95, 0.99, 0.0002, 0.5, 2.0]
MATE_DEPTH_MM = 1.0


def _pad_axes(s: int) -> np.ndarray:
    """Pad frame in the tool frame (columns x, y, z) of the finger on tool side ``s``:
    z = outward (a press into the pad is +z), y = toward the flange (up at the
    commanded pose), x = z x ... so that the two pads face each other (one turned 180°
    about the tool axis)."""
    return np.array([[s, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, s, 0.0]]).T


def _tactile_grasp(cfg: CaecConfig):
    """The ``grasp`` hook of :func:`assemblykit.sim.mpcc._build_spec`: two fingers on slide
    joints (coupled like the 2F-85 linkage, each pushed by a force actuator) with a 4 x 4
    taxel pad each, grip flats on the female and its 6 in-grasp joints."""
    mm = 1e-3
    r = TAXEL_RADIUS_MM * mm
    zc = TOOL_TCP_Z - GRIP_CENTRE_MM * mm  # grip centre, tool frame
    w = GRIP_HALF_WIDTH_MM * mm
    contact = dict(
        friction=[cfg.pad_friction, 0.005, 0.0001],
        solref=[cfg.pad_timeconst, 1.0],
        solimp=list(_PAD_SOLIMP),
        margin=0.0,
    )

    def grasp(spec: mujoco.MjSpec, tool: Any, female: Any) -> None:
        spec.option.noslip_iterations = cfg.noslip_iterations
        female.gravcomp = 0.0  # its weight hangs on the pads' friction
        gc = [0.0, 0.0, GRIP_CENTRE_MM * mm]
        for k, name in enumerate(GRASP_JOINTS):
            axis = [0.0, 0.0, 0.0]
            axis[k % 3] = 1.0
            slide = k < 3
            female.add_joint(
                name=name,
                type=mujoco.mjtJoint.mjJNT_SLIDE if slide else mujoco.mjtJoint.mjJNT_HINGE,
                axis=axis,
                pos=[0.0, 0.0, 0.0] if slide else gc,
                range=[-3 * mm, 3 * mm] if slide else [-0.2, 0.2],
                limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                damping=0.05 if slide else 2e-5,
            )
        female.add_geom(  # the two grip flats (the 3D-printed kit's adapter), one box
            name="grip_flats",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[7 * mm, w, 8.5 * mm],
            pos=gc,
            contype=2,
            conaffinity=0,
            group=3,
            mass=0,
            **contact,
        )
        for F, s in zip(FINGERS, (-1, 1), strict=True):  # L: tool -y = world +y
            finger = tool.add_body(name=f"finger_{F}", pos=[0, s * (w + r), zc], gravcomp=1.0)
            finger.add_joint(
                name=f"finger_{F}",
                type=mujoco.mjtJoint.mjJNT_SLIDE,
                axis=[0, -s, 0],  # positive = closing
                range=[-3 * mm, 3 * mm],
                limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                damping=5.0,
            )
            finger.add_geom(
                name=f"finger_{F}_body",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=[11 * mm, 3 * mm, 12 * mm],
                pos=[0, s * (r + 3.2 * mm), 0],
                material="gripper",
                contype=0,
                conaffinity=0,
                mass=0.05,
            )
            axes = _pad_axes(s)
            finger.add_site(name=f"pad_{F}", quat=_quat(axes), size=[0.001, 0, 0])
            for row in range(4):
                for col in range(4):
                    xy = np.array([(col - 1.5), (1.5 - row), 0.0]) * TAXEL_PITCH_MM * mm
                    finger.add_geom(
                        name=f"taxel_{F}_{row}{col}",
                        type=mujoco.mjtGeom.mjGEOM_SPHERE,
                        size=[r, 0, 0],
                        pos=(axes @ xy).tolist(),
                        material="insulator",
                        contype=0,
                        conaffinity=2,
                        mass=0.0005,
                        **contact,
                    )
            act = spec.add_actuator(
                name=f"grip_{F}", target=f"finger_{F}", trntype=mujoco.mjtTrn.mjTRN_JOINT
            )
            act.ctrlrange = [0.0, 20.0]
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        spec.add_equality(
            type=mujoco.mjtEq.mjEQ_JOINT,
            name1="finger_L",
            name2="finger_R",
            objtype=mujoco.mjtObj.mjOBJ_JOINT,
            data=[0, 1] + [0] * 10,
        )

    return grasp


class CaecScene(MpccScene):
    """The CAEC twin: the MPCC scene with the tactile compliant grasp.

    Parameters
    ----------
    config : CaecConfig, optional
        Scene settings (default :class:`CaecConfig`).
    episode : int, optional
        Apply this episode's randomisation (:meth:`randomise`).

    Notes
    -----
    Everything of :class:`~assemblykit.sim.mpcc.MpccScene` applies (``render``,
    ``render_pair``, ``teleport_tcp``, ``wrench``, ``contact_force``, ``offset_mm``, ...);
    the methods added or changed here are listed in the module docstring.
    """

    def __init__(self, config: CaecConfig | None = None, *, episode: int | None = None):
        cfg = config if config is not None else CaecConfig()
        if not isinstance(cfg, CaecConfig):
            raise ConfigError(f"CaecScene needs a CaecConfig, got {type(cfg).__name__}")
        super().__init__(cfg)
        m = self.model
        self._taxel_of_geom = np.full(m.ngeom, -1, np.int64)
        for f, F in enumerate(FINGERS):
            for row in range(4):
                for col in range(4):
                    self._taxel_of_geom[m.geom(f"taxel_{F}_{row}{col}").id] = 16 * f + 4 * row + col
        self._pad_sites = [m.site(f"pad_{F}").id for F in FINGERS]
        self._grip_acts = [m.actuator(f"grip_{F}").id for F in FINGERS]
        self._grasp_qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in GRASP_JOINTS])
        self._finger_qadr = np.array([m.jnt_qposadr[m.joint(f"finger_{F}").id] for F in FINGERS])
        # payload compensation (as a UR controller's payload setting): the tool lifts the
        # female's weight, which the pads carry by friction
        tool = m.body("tool").id
        m.body_gravcomp[tool] = 1.0 + m.body_mass[self._female] / m.body_mass[tool]
        self._grip = cfg.grip_force_n
        self.reset_grasp()
        if episode is not None:
            self.randomise(episode)

    def _spec(self) -> mujoco.MjSpec:
        return _build_spec(self.config, grasp=_tactile_grasp(self.config))

    # ---- grasp ---------------------------------------------------------------------------
    def randomise(self, episode: int):
        """Apply ``episode``'s visual / male / camera draws (mpcc's) and re-grasp the female
        (in-grasp offset zero, the grip settled). Returns the mpcc ``EpisodeDraw``."""
        d = super().randomise(episode)
        self.reset_grasp()
        return d

    def reset_grasp(self, settle_s: float | None = None) -> None:
        """Reset the physics (``mj_resetData``), put the arm at the aligned pose
        ``hover_mm`` above the probes (IK from the home posture) and the female at its
        nominal place in the grasp, and let the fingers settle on it at the grip force for
        ``settle_s`` (default :data:`GRASP_SETTLE_S`). Deterministic: what came before does
        not matter."""
        settle_s = GRASP_SETTLE_S if settle_s is None else float(settle_s)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        self.teleport_tcp(self.aligned_tcp(), q0=_mpcc.Q_HOME)
        d.ctrl[self._grip_acts] = self._grip
        mujoco.mj_forward(self.model, d)
        self.step(settle_s)

    def set_grip_force(self, newton: float) -> None:
        """Force of each finger's actuator [N] (the paper's range is 5-10 N)."""
        v = float(newton)
        if not 0.0 < v <= 20.0:
            raise ConfigError(f"grip force must be in (0, 20] N, got {newton!r}")
        self._grip = v
        self.data.ctrl[self._grip_acts] = v

    def grip_force(self) -> float:
        """The grip force [N]: mean force of the two finger actuators."""
        return float(np.mean(self.data.actuator_force[self._grip_acts]))

    def grasp_offset(self) -> np.ndarray:
        """The female's in-grasp joints (6,): x, y, z [mm] and rx, ry, rz [deg] in the
        female frame (x = tool x, z = the connector axis toward the flange), rotations
        about the grip centre; zero at the nominal grasp."""
        q = self.data.qpos[self._grasp_qadr]
        return np.concatenate([q[:3] * 1e3, np.rad2deg(q[3:])])

    def set_grasp_offset(self, offset: Any) -> None:
        """Set the in-grasp joints (as :meth:`grasp_offset`; kinematic, velocities zeroed:
        :meth:`step` lets the pads settle on the new pose)."""
        v = np.asarray(offset, dtype=float).ravel()
        if v.shape != (6,) or not np.all(np.isfinite(v)):
            raise ConfigError(f"grasp offset must be 6 finite numbers, got {offset!r}")
        d = self.data
        d.qpos[self._grasp_qadr] = np.concatenate([v[:3] * 1e-3, np.deg2rad(v[3:])])
        d.qvel[:] = 0.0
        mujoco.mj_forward(self.model, d)

    # ---- poses ---------------------------------------------------------------------------
    def male_tip_centre(self) -> np.ndarray:
        """World position (3,) [m] of the centre of the probe-tip plane (from the model:
        the male is fixed in the world)."""
        return self.model.body_pos[self._male] + np.array([0, 0, self.params.pin_length_mm * 1e-3])

    def target_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The episode's target TCP pose: on the male's axis, the probes ``engage_mm``
        into the holes, TCP orientation ``R_TCP``."""
        p = self.male_tip_centre() - np.array([0.0, 0.0, self.config.engage_mm * 1e-3])
        return p, R_TCP.copy()

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Actual TCP pose: the female's face centre and its TCP frame (z into the face),
        in-grasp offset included."""
        f = self._female
        return self.data.xpos[f].copy(), self.data.xmat[f].reshape(3, 3) @ _FLIP

    def deviation(self) -> np.ndarray:
        """(6,) current TCP pose minus the target: dx, dy, dz [mm] along the world axes and
        the rotation vector of ``R_target^T R_cur`` [deg] (axes of the target TCP frame:
        world x, -y, -z)."""
        p, R = self.tcp_pose()
        pt, Rt = self.target_pose()
        return np.concatenate([(p - pt) * 1e3, rotvec_deg(Rt.T @ R)])

    def command_pose(self, pos: Any, R: Any = None) -> None:
        """Move the impedance reference (the tool's nominal TCP: where the face is at zero
        in-grasp offset) to ``pos`` [m] and orientation ``R`` (default ``R_TCP``)."""
        R = R_TCP if R is None else np.asarray(R, dtype=float)
        self.data.mocap_pos[self._ref] = np.asarray(pos, dtype=float)
        self.data.mocap_quat[self._ref] = _quat(R)

    def commanded_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The impedance reference (pos [m], R)."""
        q = self.data.mocap_quat[self._ref]
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, q)
        return self.data.mocap_pos[self._ref].copy(), R.reshape(3, 3)

    def tool_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The tool's nominal TCP (site ``tcp``): pos [m], R."""
        return self.tcp_position(), self.tcp_rotation()

    def tool_pose_for(self, pos: Any, R: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """The tool pose that puts the actual TCP (face) at ``pos``, ``R`` with the current
        in-grasp offset."""
        R = R_TCP if R is None else np.asarray(R, dtype=float)
        pt, Rt = self.tool_pose()
        pf, Rf = self.tcp_pose()
        off_R, off_p = Rt.T @ Rf, Rt.T @ (pf - pt)
        R_tool = R @ off_R.T
        return np.asarray(pos, dtype=float) - R_tool @ off_p, R_tool

    def teleport_pose(self, pos: Any, R: Any = None) -> np.ndarray:
        """Teleport the arm (IK from the home posture, no dynamics) so that the actual TCP
        is at ``pos``, ``R``; the reference goes to the matching tool pose. Returns the
        joint angles."""
        p_tool, R_tool = self.tool_pose_for(pos, R)
        return self.teleport_tcp(p_tool, R_tool, q0=_mpcc.Q_HOME)

    # ---- sensing -------------------------------------------------------------------------
    def taxels(self) -> np.ndarray:
        """Noise-free taxel forces (2, 4, 4, 3) [N]: per finger (L, R), row (0 at the top,
        toward the flange), column, the force the female exerts on the taxel in the pad
        frame (x, y shear along the pad, y toward the flange; z normal into the pad)."""
        m, d = self.model, self.data
        acc = np.zeros((32, 3))
        n = d.ncon
        if n:
            g1 = self._taxel_of_geom[d.contact.geom1[:n]]
            g2 = self._taxel_of_geom[d.contact.geom2[:n]]
            f6 = np.zeros(6)
            for i in np.flatnonzero((g1 >= 0) | (g2 >= 0)):
                mujoco.mj_contactForce(m, d, i, f6)
                fw = d.contact.frame[i].reshape(3, 3).T @ f6[:3]  # on geom2, from geom1
                if g2[i] >= 0:
                    acc[g2[i]] += fw
                else:
                    acc[g1[i]] -= fw
        out = np.empty((2, 16, 3))
        for f, sid in enumerate(self._pad_sites):
            out[f] = acc[16 * f : 16 * f + 16] @ d.site_xmat[sid].reshape(3, 3)
        return out.reshape(2, 4, 4, 3)

    def sample_taxels(self, seconds: float) -> np.ndarray:
        """Step ``seconds`` and return the taxels sampled at 125 Hz (after each 8 ms),
        (n, 2, 4, 4, 3) with ``n = round(seconds * 125)`` (at least 1)."""
        n = max(1, int(round(seconds * TAXEL_RATE_HZ)))
        out = np.empty((n, 2, 4, 4, 3))
        for k in range(n):
            self.step(1.0 / TAXEL_RATE_HZ)
            out[k] = self.taxels()
        return out

    def insertion_depth_mm(self) -> float:
        """How far the female's face is below the probe-tip plane [mm] (negative: above)."""
        return float((self.male_tip_centre()[2] - self.data.xpos[self._female][2]) * 1e3)

    def mated(self) -> bool:
        """The probes are in the holes: the face more than ``MATE_DEPTH_MM`` (1 mm, past
        both lead-ins) below the probe tips, which the geometry allows only when aligned."""
        return self.insertion_depth_mm() > MATE_DEPTH_MM

    def camera_channels(self, *, size: int | None = None) -> np.ndarray:
        """The camera pair as (6, H, W) uint8: cam_x RGB, cam_y RGB (no pixel noise;
        ``size`` default ``config.height``)."""
        size = size or self.config.height
        rgb, _ = self.render_pair(CAMERAS, height=size, width=size, segmentation=False)
        return _chw(rgb)

    def observation(self, filtered_taxels: Any, *, size: int | None = None) -> np.ndarray:
        """(9, H, W) uint8: :meth:`camera_channels` and the tactile image of
        ``filtered_taxels`` (2, 4, 4, 3); two of them make the 18-channel input
        (:func:`stack_observation`)."""
        from assemblykit.sim.tactile import tactile_image

        size = size or self.config.height
        tac = tactile_image(filtered_taxels, size=size)
        return np.concatenate([self.camera_channels(size=size), tac])


# ---- episode draws ------------------------------------------------------------------------


@dataclass(frozen=True)
class CaecDraw:
    """The posture disturbances of one episode (from ``SeedSequence([seed, episode, 7])``).

    ``start_mm`` / ``start_deg``: the start deviation of the face the robot commands
    (position, rotation vector about the target TCP axes); ``grasp_kick``: the in-grasp
    offset an incidental collision gives the female after the reference (as
    :meth:`CaecScene.grasp_offset`, mm and deg); ``servo_noise``: (S, 6) per-step error
    of the simulated servo (mm, deg)."""

    start_mm: tuple[float, float, float]
    start_deg: tuple[float, float, float]
    grasp_kick: tuple[float, ...]
    servo_noise: tuple[tuple[float, ...], ...]

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def caec_draw(config: CaecConfig, episode: int) -> CaecDraw:
    """The disturbances of ``episode`` (seed 002 §4.2): position error of norm uniform in
    ``[0, max_position_mm]`` in a uniform direction, rotations uniform in
    ``±max_rotation_deg`` about roll, pitch and yaw, and the in-grasp kick."""
    rng = np.random.default_rng(np.random.SeedSequence([config.seed, int(episode), 7]))
    u = rng.normal(size=3)
    u /= np.linalg.norm(u)
    start = u * rng.uniform(0.0, config.max_position_mm)
    rot = rng.uniform(-config.max_rotation_deg, config.max_rotation_deg, 3)
    km, kd = config.grasp_kick_mm, config.grasp_kick_deg
    kick = np.concatenate(
        [rng.uniform(-km, km, 3) * [1.0, 0.0, 1.0], rng.uniform(-kd, kd, 3)]
    )  # no kick along the pad normal (y): the squeezing fingers undo it
    scale = np.array([config.servo_noise_mm] * 3 + [config.servo_noise_deg] * 3)
    noise = rng.normal(size=(config.samples_per_episode, 6)) * scale
    return CaecDraw(
        start_mm=tuple(float(v) for v in start),
        start_deg=tuple(float(v) for v in rot),
        grasp_kick=tuple(float(v) for v in kick),
        servo_noise=tuple(tuple(float(v) for v in r) for r in noise),
    )


# ---- data collection ----------------------------------------------------------------------

_POSES = ("ref", "cur")


def image_layout() -> list[str]:
    """Names of the 18 ``images`` channels of a caec Dataset."""
    cams = [f"{p}/{c}/{ch}" for p in _POSES for c in CAMERAS for ch in "RGB"]
    return cams + [f"{p}/tactile/{ch}" for p in _POSES for ch in "RGB"]


def stack_observation(ref: np.ndarray, cur: np.ndarray) -> np.ndarray:
    """The 18-channel observation in the dataset's order from two (9, H, W) halves, each
    ``[cam_x RGB, cam_y RGB, tactile RGB]`` (as :meth:`CaecScene.observation` gives)."""
    ref, cur = np.asarray(ref), np.asarray(cur)
    if ref.shape != cur.shape or ref.ndim != 3 or ref.shape[0] != 9:
        raise ConfigError(f"need two (9, H, W) halves, got {ref.shape} and {cur.shape}")
    return np.concatenate([ref[:6], cur[:6], ref[6:], cur[6:]])


def _channel_names() -> tuple[str, ...]:
    from assemblykit.sim.tactile import taxel_channel_names

    names = taxel_channel_names()
    return tuple(f"{p}/{n}" for p in _POSES for n in names)


_SCENE_CACHE: dict[str, CaecScene] = {}


def _scene_for(cfg: CaecConfig) -> CaecScene:
    """One compiled scene per worker process and config (re-randomised per episode)."""
    key = json.dumps(cfg.to_dict(), sort_keys=True)
    if key not in _SCENE_CACHE:
        for s in _SCENE_CACHE.values():
            s.close()
        _SCENE_CACHE.clear()
        _SCENE_CACHE[key] = CaecScene(cfg)
    return _SCENE_CACHE[key]


class _Recorder:
    """Steps a scene at 125 Hz, adding noise to and Kalman-filtering the taxel stream."""

    def __init__(self, scene: CaecScene, cfg: CaecConfig, episode: int):
        from assemblykit.sim.tactile import TaxelKalman, TaxelNoise

        self.scene, self.cfg = scene, cfg
        self.noise = TaxelNoise(
            gaussian_std_n=cfg.taxel_noise_std_n,
            impulse_prob=cfg.taxel_impulse_prob,
            impulse_n=cfg.taxel_impulse_n,
            seed=np.random.SeedSequence([cfg.seed, int(episode), 8]),
        )
        self.kalman = TaxelKalman(
            process_std_n=cfg.kalman_process_std_n,
            measurement_std_n=cfg.kalman_measurement_std_n,
        )
        self.raw: list[np.ndarray] = []
        self.filtered: np.ndarray | None = None
        self.clean: np.ndarray | None = None

    def tick(self) -> None:
        self.scene.step(1.0 / TAXEL_RATE_HZ)
        self.clean = self.scene.taxels()
        z = self.noise(self.clean)
        self.raw.append(z)
        del self.raw[: -self.cfg.tactile_window]
        self.filtered = self.kalman.update(z)

    def window(self) -> np.ndarray:
        """(96, T) float32: the last ``tactile_window`` raw samples (the first repeated
        if fewer were taken)."""
        w = self.raw[-self.cfg.tactile_window :]
        w = [w[0]] * (self.cfg.tactile_window - len(w)) + w
        return np.stack(w).reshape(len(w), -1).T.astype(np.float32)


def _slerp_pose(p0, R0, p1, R1, a: float) -> tuple[np.ndarray, np.ndarray]:
    return p0 + a * (p1 - p0), R0 @ rotmat_deg(a * rotvec_deg(R0.T @ R1))


def _run_episode(cfg: CaecConfig, i: int) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Simulate episode ``i``; returns the sample arrays and per-sample diagnostics."""
    from assemblykit.sim.tactile import tactile_image

    scene = _scene_for(cfg)
    scene.randomise(i)
    draw = caec_draw(cfg, i)
    rec = _Recorder(scene, cfg, i)
    pix = np.random.default_rng(np.random.SeedSequence([cfg.seed, i, 2]))
    H = cfg.height

    def shoot() -> np.ndarray:
        rgb, masks = scene.render_pair(CAMERAS, segmentation=cfg.remove_background)
        if cfg.pixel_noise > 0:
            rgb = np.clip(rgb + pix.normal(0, cfg.pixel_noise, rgb.shape), 0, 255).astype(np.uint8)
        if cfg.remove_background:
            rgb = rgb * (masks > 0)[..., None].astype(np.uint8)
        return _chw(rgb)

    def observe() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        tac = tactile_image(rec.filtered, size=H)
        return shoot(), tac, rec.window()

    # reference: the face at the target pose, nominal grasp, at rest
    pt, Rt = scene.target_pose()
    scene.teleport_pose(pt, Rt)
    p_ref, R_ref = scene.tool_pose()
    pf, Rf = scene.tcp_pose()
    off_R, off_p = R_ref.T @ Rf, R_ref.T @ (pf - p_ref)
    for _ in range(cfg.tactile_window):
        rec.tick()
    ref_cam, ref_tac, ref_x = observe()
    ref_dev = scene.deviation()

    def tool_for(dp_mm: np.ndarray, rv_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        R = Rt @ rotmat_deg(rv_deg)
        R_tool = R @ off_R.T
        p = pt + dp_mm * 1e-3 - R_tool @ off_p
        p[2] = max(p[2], p_ref[2] - cfg.press_mm * 1e-3)  # a light press at most
        return p, R_tool

    # an incidental collision shifts the female in the grasp; the approach starts above
    scene.set_grasp_offset(draw.grasp_kick)
    p_cmd, R_cmd = tool_for(np.asarray(draw.start_mm), np.asarray(draw.start_deg))
    top = p_cmd + np.array([0, 0, cfg.approach_mm * 1e-3])
    scene.teleport_tcp(top, R_cmd, q0=_mpcc.Q_HOME)
    n_app = max(1, int(round(APPROACH_S * TAXEL_RATE_HZ)))
    for j in range(n_app):  # descend to the start pose; the first step below settles it
        scene.command_pose(top + (p_cmd - top) * min(1.0, 1.5 * (j + 1) / n_app), R_cmd)
        rec.tick()
    n_move = max(1, int(round(cfg.move_s * TAXEL_RATE_HZ)))
    n_settle = max(1, int(round(cfg.settle_s * TAXEL_RATE_HZ)))
    S = cfg.samples_per_episode
    gain = 1.0 - cfg.servo_final_fraction ** (1.0 / (S - 1)) if S > 1 else 0.0
    out = {
        "cam": np.empty((S, 6, H, H), np.uint8),
        "tac": np.empty((S, 3, H, H), np.uint8),
        "x": np.empty((S, 96, cfg.tactile_window), np.float32),
        "dev": np.empty((S, 6)),
    }
    info: dict[str, Any] = {
        "contact_force": np.empty((S, 3)),
        "mated": np.empty(S, bool),
        "grasp_offset": np.empty((S, 6)),
        "ref_deviation": ref_dev,
        "draw": draw,
    }
    for k in range(S):
        p0, R0 = scene.commanded_pose()
        for j in range(n_move):
            scene.command_pose(*_slerp_pose(p0, R0, p_cmd, R_cmd, (j + 1) / n_move))
            rec.tick()
        for _ in range(n_settle):
            rec.tick()
        out["cam"][k], out["tac"][k], out["x"][k] = observe()
        dev = scene.deviation()
        out["dev"][k] = dev
        info["contact_force"][k] = scene.contact_force()
        info["mated"][k] = scene.mated()
        info["grasp_offset"][k] = scene.grasp_offset()
        # the simulated servo: remove a fixed fraction of the true deviation, imperfectly
        step = -gain * dev + np.asarray(draw.servo_noise[k])
        p_cmd = p_cmd + step[:3] * 1e-3
        p_cmd[2] = max(p_cmd[2], p_ref[2] - cfg.press_mm * 1e-3)
        R_cmd = R_cmd @ rotmat_deg(step[3:])
    out.update(ref_cam=ref_cam, ref_tac=ref_tac, ref_x=ref_x)
    return out, info


def _meta(cfg: CaecConfig) -> dict[str, Any]:
    p = cfg.params
    return {
        "task": "caec-alignment",
        "seed_paper": "002",
        "scene": "caec",
        "caec": cfg.to_dict(),
        "config": cfg.to_dict(),
        "connector": dataclasses.asdict(p) | {"clearance_mm": p.clearance_mm},
        "image_layout": image_layout(),
        "images": (
            "[ref cam_x RGB, ref cam_y RGB, cur cam_x RGB, cur cam_y RGB, ref tactile RGB, "
            "cur tactile RGB]; tactile = assemblykit.sim.tactile.tactile_image(Kalman-"
            "filtered taxels, size=H)"
        ),
        "X": (
            f"raw (noisy, unfiltered) taxel series at {TAXEL_RATE_HZ:g} Hz, the last "
            f"{cfg.tactile_window} samples ending at the observation: 96 'ref/' channels "
            "(at the reference), then 96 'cur/' channels"
        ),
        "targets": (
            "current TCP (female face) pose minus the target pose: dx, dy, dz [mm] world "
            "axes; rx, ry, rz [deg] = rotation vector of R_target^T R_cur (target TCP axes "
            "= world x, -y, -z); the aligning move is minus the target"
        ),
        "target_pose": "aligned on the male's axis, the probes engage_mm into the holes",
        "groups": "episode index: one servo-like alignment sequence, samples in time order",
        "taxel_frame": (
            "per finger (L at world +y, R at world -y), row 0 toward the flange; x, y shear "
            "along the pad (y toward the flange), z normal into the pad [N]"
        ),
        "split": "assemblykit.data.train_val_test_split(len(ds), (7, 2, 1), groups=ds.groups)",
        "episode_draws": "assemblykit.sim.caec.caec_draw(config, episode)",
    }


def _dataset(cfg: CaecConfig, n: int, arrays: dict[str, np.ndarray] | None, i: int = 0):
    from assemblykit.data import Dataset

    H, T = cfg.height, cfg.tactile_window
    if arrays is None:
        images = np.zeros((0, 18, H, H), np.uint8)
        X = np.zeros((0, 192, T), np.float32)
        targets = np.zeros((0, 6), np.float32)
    else:
        a = arrays
        images = np.concatenate(
            [
                np.broadcast_to(a["ref_cam"], (n, 6, H, H)),
                a["cam"],
                np.broadcast_to(a["ref_tac"], (n, 3, H, H)),
                a["tac"],
            ],
            axis=1,
        )
        X = np.concatenate([np.broadcast_to(a["ref_x"], (n, 96, T)), a["x"]], axis=1)
        targets = a["dev"].astype(np.float32)
    return Dataset(
        X=np.ascontiguousarray(X),
        targets=targets,
        target_names=("dx", "dy", "dz", "rx", "ry", "rz"),
        target_units=("mm", "mm", "mm", "deg", "deg", "deg"),
        images=np.ascontiguousarray(images),
        groups=np.full(n, i, np.int64),
        channel_names=_channel_names(),
        channel_units=("N",) * 192,
        sample_rate=TAXEL_RATE_HZ,
        meta=_meta(cfg),
    )


def caec_episode(params: dict[str, Any]):
    """One episode as a Dataset of ``samples_per_episode`` samples (picklable for workers).

    ``params``: ``config`` (a :meth:`CaecConfig.to_dict`) and ``index`` (the episode).
    """
    cfg = CaecConfig.from_dict(params["config"])
    i = int(params["index"])
    arrays, _ = _run_episode(cfg, i)
    return _dataset(cfg, cfg.samples_per_episode, arrays, i)


def episode_params(config: CaecConfig) -> tuple[list[dict[str, Any]], list[str]]:
    """Per-episode ``params`` for :func:`caec_episode` and their resume keys."""
    cd = config.to_dict()
    params = [{"config": cd, "index": i} for i in range(config.n_episodes)]
    keys = [f"seed{config.seed}-ep{i:05d}" for i in range(config.n_episodes)]
    return params, keys


def _collect(
    cfg_dict: dict[str, Any], out: str | None, workers: int, progress: bool, limit: int | None
):
    """The recording loop (runs in a spawned process that may render)."""
    from assemblykit.sim.record import run_episodes

    cfg = CaecConfig.from_dict(cfg_dict)
    params, keys = episode_params(cfg)
    if limit is not None:
        params, keys = params[:limit], keys[:limit]
    results = run_episodes(
        caec_episode,
        params,
        out=out,
        template=_dataset(cfg, 0, None) if out is not None else None,
        keys=keys,
        workers=workers,
        progress=progress,
        description="caec",
        keep_results=out is None,
    )
    return results if out is None else None


@SCENES.register("caec", seed=2, kind="connector-visuo-tactile")
def simulate_caec(
    config: CaecConfig | None = None,
    out: str | Path | None = None,
    *,
    workers: int = 1,
    progress: bool = True,
    limit: int | None = None,
    verbose: bool = False,
):
    """Collect the visuo-tactile alignment sequences of seed 002 §4.2.

    Parameters
    ----------
    config : CaecConfig, optional
        Default :class:`CaecConfig` (1000 episodes x 20 = 20,000 samples).
    out : path, optional
        HDF5 file, written episode by episode through
        :class:`~assemblykit.data.DatasetWriter` and resumable (finished episodes are
        skipped when the run is repeated with the same config).
    workers : int, default 1
        Rendering processes; rendering always happens in spawned processes (as
        :func:`assemblykit.sim.mpcc.simulate_mpcc`), so this process holds no GL context.
    progress : bool, default True
    limit : int, optional
        Record only the first ``limit`` episodes (a chunk of a long run; call again
        without it to complete the file).
    verbose : bool, default False
        Print the samples and frames per second.

    Returns
    -------
    Dataset
        The layout of the module docstring; ``meta["wall_seconds"]``,
        ``meta["frames_per_second"]`` describe the run.
    """
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from assemblykit.data import Dataset, load_dataset

    cfg = config if config is not None else CaecConfig()
    if not isinstance(cfg, CaecConfig):
        raise ConfigError(f"simulate_caec: config must be a CaecConfig, got {type(cfg).__name__}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"simulate_caec: workers must be an int >= 1, got {workers!r}")
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, int) or limit < 1):
        raise ConfigError(f"simulate_caec: limit must be an int >= 1, got {limit!r}")
    out_path = Path(out) if out is not None else None
    before = 0
    if out_path is not None:
        for p in (out_path.with_name(out_path.name + ".partial"), out_path):
            if p.exists():
                old, before = _mpcc._file_state(p)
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
    args = (cfg.to_dict(), str(out_path) if out_path else None, workers, progress, limit)
    todo = min(limit or cfg.n_episodes, cfg.n_episodes) - before // cfg.samples_per_episode
    if workers > 1 and todo > 1:
        results = _collect(*args)  # the workers render, this process does not
    else:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(1, mp_context=ctx) as ex:
            results = ex.submit(_collect, *args).result()
    wall = time.perf_counter() - t0
    if out_path is not None:
        ds = load_dataset(out_path)
    else:
        ds = Dataset.concat(results)
        ds.meta = _meta(cfg)
    new = len(ds) - before
    frames = 2 * (new + new // cfg.samples_per_episode) * (2 if cfg.remove_background else 1)
    ds.meta.update(
        wall_seconds=wall,
        frames_rendered=frames,
        frames_per_second=frames / wall if wall > 0 else float("inf"),
        workers=workers,
    )
    if verbose:
        print(
            f"caec: {len(ds)} samples ({new} new) of {cfg.height}x{cfg.width} in {wall:.1f} s "
            f"wall = {ds.meta['frames_per_second']:.1f} frames/s incl. process start "
            f"({workers} worker(s))"
        )
    return ds


# ---- figure -------------------------------------------------------------------------------


def plot_caec_samples(ds: Any, path: str | Path) -> Path:
    """Two PNGs. ``path``: the first episode's first, middle and last samples (reference
    and current camera images, reference and current tactile images), titled with the
    6-DoF deviation. ``<stem>_tactile.png``: the raw vs Kalman-filtered tactile image
    (:func:`assemblykit.sim.tactile.plot_tactile`) of the sample whose tactile image
    differs most from its reference (the hardest contact); the filtered reading is
    re-computed from that sample's stored raw window."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from assemblykit.sim.tactile import TAXEL_SHAPE, TaxelKalman, plot_tactile

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    groups = ds.groups if ds.groups is not None else np.zeros(len(ds), np.int64)
    ep = np.flatnonzero(groups == groups[0])
    rows = sorted({int(ep[0]), int(ep[len(ep) // 2]), int(ep[-1])})
    cols = (("ref cam_x", 0), ("cur cam_x", 6), ("cur cam_y", 9), ("ref tactile", 12))
    cols += (("cur tactile", 15),)
    fig, axes = plt.subplots(len(rows), 5, figsize=(10.0, 2.2 * len(rows)), squeeze=False)
    for r, i in enumerate(rows):
        im = ds.images[i]
        for c, (title, lo) in enumerate(cols):
            axes[r, c].imshow(np.transpose(im[lo : lo + 3], (1, 2, 0)))
            axes[r, c].set_xticks([])
            axes[r, c].set_yticks([])
            if r == 0:
                axes[r, c].set_title(title, fontsize=8)
        t = ds.targets[i]
        axes[r, 0].set_ylabel(
            f"sample {i}\nd [mm] "
            + " ".join(f"{v:+.2f}" for v in t[:3])
            + "\nr [deg] "
            + " ".join(f"{v:+.2f}" for v in t[3:]),
            fontsize=6,
        )
    fig.suptitle("CAEC twin: one alignment sequence, reference vs current (seed 002)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    diff = np.abs(ds.images[:, 15:18].astype(np.int16) - ds.images[:, 12:15]).mean(axis=(1, 2, 3))
    i = int(np.argmax(diff))
    raw = ds.X[i, 96:].T.reshape((-1, *TAXEL_SHAPE))
    filt = TaxelKalman().filter_series(raw)[-1]
    plot_tactile(
        raw[-1],
        filt,
        path.with_name(f"{path.stem}_tactile.png"),
        title=f"sample {i}: raw vs Kalman-filtered ({len(raw)} samples at 125 Hz)",
    )
    return path

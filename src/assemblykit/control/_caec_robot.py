"""The CAEC twin (:mod:`assemblykit.sim.caec`) behind the Robot protocol, in 6-DoF.

6-DoF extension of the Robot protocol
-------------------------------------
:class:`~assemblykit.control.robot.Robot` moves the TCP by translations only. The CAEC servo
(seed 002 §3.4) also turns it, so the robots here add one method and keep the others:

- ``move_pose_relative(delta6)``: ``(dx, dy, dz)`` [mm] along the task axes and
  ``(drx, dry, drz)`` [rad], a rotation vector applied in the TCP's own frame
  (``R <- R · exp([dr]x)``), the convention of the dataset's rotation targets
  (rotation vector of ``R_target^T R_current``): a servo that commands ``-prediction``
  turns the part back onto the target;
- ``move_relative(delta_mm)`` is ``move_pose_relative([*delta_mm, 0, 0, 0])``;
- ``pose()`` is ``(x, y, z [mm], rx, ry, rz [rad])``, the rotation vector of
  ``R_start^T R_tcp``.

:class:`PoseSafeRobot` is :class:`~assemblykit.control.safety.SafeRobot` for such robots: it
keeps the force, workspace, watchdog and non-finite checks and refuses a control cycle whose
commanded translation exceeds ``max_step_mm`` (0.5 mm) or rotation ``max_rot_step_rad``
(0.1 rad) (seed 002 §4.4.3's per-cycle increments) or whose speed — the cycle's motion over
``cycle_s``, since the robot runs each move over one cycle — exceeds ``max_speed_mm_s``
(10 mm/s) or ``max_rot_speed_rad_s`` (1.5 rad/s), and a commanded orientation more than
``max_rotation_rad - rotation_margin_rad`` from the start one (the rotational workspace,
kept ``rotation_margin_rad`` inside the limit the true orientation must respect). At every
sample it also watches the *measured* orientation (SafeRobot's measured-pose stop,
``stop_horizon_s``): a protective stop when the tilt, extrapolated the horizon ahead at
its rate, would come within half the margin of ``max_rotation_rad``. The command bound
alone was not enough: a garbage servo turning the tool at the 1.5 rad/s limit in one
direction for a few cycles got it to the commanded 0.19 rad at speed, and after the stop
it coasted to 0.2052 rad (``assemblykit faults --strategy caec-servo``, garbage model 1,
trial 83; 0.2020 rad on the twin in ``tests/control/test_caec_loop.py``, 0.1636 rad with
the watch). A violation is recorded,
the robot retracts and :class:`~assemblykit.errors.SafetyError` stops the trial, as in
SafeRobot.

Start state of a trial (seed 002 §4.2), as the collection's episodes
-------------------------------------------------------------------
:class:`CaecTwinRobot` starts a trial as :mod:`assemblykit.sim.caec` starts an episode:
the scene's randomisation draw ``episode`` and the disturbances of
:func:`assemblykit.sim.caec.caec_draw` (a position error of norm uniform in [0, 2.5] mm in a
uniform 3-D direction, roll / pitch / yaw uniform in ±3°, then the in-grasp kick of an
incidental collision). The **reference** half of the observation (camera pair and tactile
image, Kalman filter warmed up over ``tactile_window`` samples) is taken once, at the target
pose with the nominal grasp, before the kick: in a cell, the pose and images taught once
for the receptacle; it is exactly the dataset's "ref". The robot then descends from
``approach_mm`` above to the disturbed start and believes it stands at the target (the
calibrated placement): the task frame's origin and orientation are the commanded tool pose
at the start; the true deviation (:meth:`CaecTwinRobot.true_deviation`, the dataset's
targets) is for reports only.

Sensing: the arm and the wrist F/T run at ``sample_rate`` (500 Hz: the safety layer checks
the force at every sample); the taxels are sampled at 125 Hz (every 8 ms of twin time), get
:class:`~assemblykit.sim.tactile.TaxelNoise` and are filtered online by
:class:`~assemblykit.sim.tactile.TaxelKalman`; the current tactile image is that of the
filtered taxels, as in the dataset. Rendering needs GL in a process where torch came first
(:func:`~assemblykit.control._mpcc_robot.prepare_render_process`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from assemblykit.control._mpcc_robot import TwinSensors
from assemblykit.control.safety import SAFETY_KINDS, SafeRobot, SafetyLimits
from assemblykit.errors import ConfigError, SafetyError

__all__ = [
    "CAEC_SAFETY_KINDS",
    "CYCLE_S",
    "CaecTwinRobot",
    "PoseSafeRobot",
    "PoseSafetyLimits",
]

#: Servo period: 125 Hz (seed 002 §4.4.3).
CYCLE_S = 0.008
#: SafeRobot's kinds plus the speed limit.
CAEC_SAFETY_KINDS = (*SAFETY_KINDS, "speed")
_EPS = 1e-9


@dataclass
class PoseSafetyLimits(SafetyLimits):
    """:class:`SafetyLimits` plus seed 002 §4.4.3's rotation and speed limits.

    Parameters
    ----------
    max_step_mm : float, default 0.5
        Translation commanded in one control cycle.
    max_rot_step_rad : float, default 0.1
        Rotation commanded in one control cycle.
    max_speed_mm_s, max_rot_speed_rad_s : float, default 10, 1.5
        Commanded speeds (a cycle's motion over ``cycle_s``).
    max_rotation_rad : float, default 0.2
        The orientation at most this far from the start one (about 11°; the start
        disturbance is at most 3° per axis).
    rotation_margin_rad : float, default 0.01
        Commands stay this far inside ``max_rotation_rad``, the limit of the true
        orientation, and the measured-orientation stop acts half of it inside.
    cycle_s : float, default 0.008
        The control period over which the robot runs each move.
    stop_horizon_s : float, default 0.06
        SafeRobot's measured-pose stop, here on the orientation too
        (:meth:`PoseSafeRobot._watch_pose`): the arm's stopping time after a protective
        stop. Measured on the garbage-servo trials of the faults run: a tool turning at
        1.5 rad/s coasted 0.055 rad after the stop, one at 0.37 rad/s 0.0175 rad (0.037
        and 0.047 s at the speed at the stop); with 0.03 and 0.05 s the second still came
        within 0.001 rad of the stop's bound, with 0.06 s it stops 0.008 rad inside the
        limit.
    """

    max_step_mm: float = 0.5
    max_rot_step_rad: float = 0.1
    max_speed_mm_s: float = 10.0
    max_rot_speed_rad_s: float = 1.5
    max_rotation_rad: float = 0.2
    rotation_margin_rad: float = 0.01
    cycle_s: float = CYCLE_S
    stop_horizon_s: float | None = 0.06

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("max_rot_step_rad", "max_speed_mm_s", "max_rot_speed_rad_s", "max_rotation_rad", "cycle_s"):  # fmt: skip
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (v > 0 and math.isfinite(v)):  # fmt: skip
                raise ConfigError(f"PoseSafetyLimits.{name} must be a finite number > 0, got {v!r}")
            setattr(self, name, float(v))
        m = self.rotation_margin_rad
        if isinstance(m, bool) or not isinstance(m, (int, float)) or not 0 <= m < self.max_rotation_rad:  # fmt: skip
            raise ConfigError(f"PoseSafetyLimits.rotation_margin_rad must be in [0, max_rotation_rad), got {m!r}")  # fmt: skip
        self.rotation_margin_rad = float(m)


class PoseSafeRobot(SafeRobot):
    """:class:`SafeRobot` for a robot with ``move_pose_relative`` (module docstring).

    Parameters
    ----------
    robot : robot with ``move_pose_relative(delta6)``
    limits : PoseSafetyLimits, optional
    """

    def __init__(self, robot: Any, limits: PoseSafetyLimits | None = None):
        limits = limits if limits is not None else PoseSafetyLimits()
        if not isinstance(limits, PoseSafetyLimits):
            raise ConfigError(f"PoseSafeRobot needs PoseSafetyLimits, got {type(limits).__name__}")
        if not callable(getattr(robot, "move_pose_relative", None)):
            raise ConfigError("PoseSafeRobot needs a robot with move_pose_relative(delta6)")
        super().__init__(robot, limits)
        pose = np.asarray(robot.pose(), dtype=float).reshape(-1)
        self._rot0 = Rotation.from_rotvec(pose[3:6])
        self._rot = self._rot0
        self._cycle_p = np.zeros(3)
        self._cycle_r = np.zeros(3)

    @property
    def rotation_target(self) -> np.ndarray:
        """The commanded orientation, rotation vector of ``R_start^T R_cmd`` [rad]."""
        return (self._rot0.inv() * self._rot).as_rotvec()

    def counts(self) -> dict[str, int]:
        out = dict.fromkeys(CAEC_SAFETY_KINDS, 0)
        for e in self.events:
            out[e.kind] = out.get(e.kind, 0) + 1
        return out

    def move_relative(self, delta_mm: Any) -> None:
        """Translation only: ``move_pose_relative([*delta_mm, 0, 0, 0])``."""
        delta = np.asarray(delta_mm, dtype=float).reshape(-1)
        if delta.shape != (3,):
            raise ConfigError(f"move_relative needs 3 values (dx, dy, dz) in mm, got {delta.shape}")
        self.move_pose_relative(np.concatenate([delta, np.zeros(3)]))

    def move_pose_relative(self, delta6: Any) -> None:
        """Command a 6-DoF increment after checking it; a violation stops and retracts."""
        if self.stopped:
            raise SafetyError("the safety layer has stopped this robot; start a new trial")
        d = np.asarray(delta6, dtype=float).reshape(-1)
        if d.shape != (6,):
            raise ConfigError(f"move_pose_relative needs 6 values (mm, mm, mm, rad, rad, rad), got {d.shape}")  # fmt: skip
        self.check_finite(d, "commanded move")
        lim = self.limits
        cyc_p = self._cycle_p + d[:3]
        cyc_r = (Rotation.from_rotvec(self._cycle_r) * Rotation.from_rotvec(d[3:])).as_rotvec()
        lp, lr = float(np.linalg.norm(cyc_p)), float(np.linalg.norm(cyc_r))
        for value, limit, what, unit in (
            (lp, lim.max_step_mm, "translation step", "mm"),
            (lr, lim.max_rot_step_rad, "rotation step", "rad"),
        ):
            if value > limit * (1 + _EPS):
                self._violate("step", value, limit, f"commanded {what} {value:.4f} {unit} in one cycle exceeds {limit} {unit}")  # fmt: skip
        for value, limit, what, unit in (
            (lp / lim.cycle_s, lim.max_speed_mm_s, "speed", "mm/s"),
            (lr / lim.cycle_s, lim.max_rot_speed_rad_s, "rotation speed", "rad/s"),
        ):
            if value > limit * (1 + _EPS):
                self._violate("speed", value, limit, f"commanded {what} {value:.3f} {unit} exceeds {limit} {unit}")  # fmt: skip
        new = self._target + d[:3]
        self._check_target(new)
        rot = self._rot * Rotation.from_rotvec(d[3:])
        tilt = float((self._rot0.inv() * rot).magnitude())
        bound = lim.max_rotation_rad - lim.rotation_margin_rad
        if tilt > bound:
            self._violate("workspace", tilt, bound, f"commanded orientation {tilt:.4f} rad from the start exceeds {bound:g} rad (max_rotation_rad={lim.max_rotation_rad} less the {lim.rotation_margin_rad:g} rad margin)")  # fmt: skip
        self.robot.move_pose_relative(d)
        self._target, self._rot = new, rot
        self._cycle_p, self._cycle_r = cyc_p, cyc_r
        self._stats.commands += 1

    def _watch_pose(self) -> np.ndarray:
        """SafeRobot's measured-position stop plus the orientation's: the measured tilt from
        the start orientation, extrapolated ``stop_horizon_s`` ahead at its rate over the
        last sample, must stay ``rotation_margin_rad / 2`` within ``max_rotation_rad``."""
        last = self._last_pose
        pose = super()._watch_pose()
        lim = self.limits
        tilt = float(np.linalg.norm(pose[3:6]))
        rate = 0.0 if last is None else (tilt - float(np.linalg.norm(last[3:6]))) * self.sample_rate
        ahead = tilt + max(rate, 0.0) * lim.stop_horizon_s
        bound = lim.max_rotation_rad - lim.rotation_margin_rad / 2
        if ahead > bound:
            self._violate("workspace", ahead, bound, f"protective stop: measured orientation {tilt:.4f} rad from the start, turning {rate:.2f} rad/s away from it, would pass {bound:g} rad (max_rotation_rad={lim.max_rotation_rad} less half the {lim.rotation_margin_rad:g} rad margin) within the {lim.stop_horizon_s:g} s stop horizon")  # fmt: skip
        return pose

    def step(self, seconds: float) -> None:
        """Run the robot (force and watchdog checked at every sample); a new cycle begins."""
        self._cycle_p = np.zeros(3)
        self._cycle_r = np.zeros(3)
        super().step(seconds)


class CaecTwinRobot(TwinSensors):
    """The CAEC twin as a 6-DoF robot with cameras and taxels (module docstring).

    Parameters
    ----------
    scene : CaecScene
        A compiled scene (reused across trials of a worker; re-randomised here).
    episode : int
        Randomisation draw and disturbances (:func:`assemblykit.sim.caec.caec_draw`).
    render : bool, default True
        Render the reference (needs GL); :meth:`observation` needs it.
    sample_rate : float, default 500
        Arm and F/T ticks per second (a multiple of the 125 Hz taxel rate).
    settle_s : float, default 0.3
        Rest at the start pose after the descent.
    history_samples : int, default 512
    calibration_error_mm : (float, float), default (0, 0)
        An extra placement error [mm] (x, y, world axes) added to the episode's start
        position: the cell's calibration of the receptacle is off by it (the fault
        injector's calibration drift). The robot still believes the start is the target
        and the reference is still taken at the true target, so the true deviation grows
        by it while the believed frame stays.

    Attributes
    ----------
    reference : ndarray (9, H, W) uint8 or None
        Reference camera pair and tactile image.
    draw : CaecDraw
        The trial's disturbances.
    start_deviation : ndarray (6,)
    """

    channel_names = ("fx", "fy", "fz", "mx", "my", "mz")

    def __init__(
        self,
        scene: Any,
        *,
        episode: int,
        render: bool = True,
        sample_rate: float = 500.0,
        settle_s: float = 0.3,
        history_samples: int = 512,
        calibration_error_mm: tuple[float, float] = (0.0, 0.0),
    ):
        from collections import deque

        from assemblykit.sim import caec as sc_mod
        from assemblykit.sim._ur5e import Q_HOME
        from assemblykit.sim.tactile import TaxelKalman, TaxelNoise

        cal = np.asarray(calibration_error_mm, dtype=float).reshape(-1)
        if cal.shape != (2,) or not np.isfinite(cal).all():
            raise ConfigError(f"calibration_error_mm must be 2 finite numbers (x, y) [mm], got {calibration_error_mm!r}")  # fmt: skip
        self.calibration_error_mm = cal
        self._sc = sc_mod
        self.scene = sc = scene
        self.config = cfg = scene.config
        rate = sc_mod.TAXEL_RATE_HZ
        self._per_taxel = max(1, int(round(float(sample_rate) / rate)))
        self.sample_rate = rate * self._per_taxel
        self._motion_ticks = max(1, int(round(CYCLE_S * self.sample_rate)))
        # pixel and taxel noise seeded as the collection's episode: the reference is the
        # dataset's "ref" of that episode, bit for bit
        self._pix = np.random.default_rng(np.random.SeedSequence([cfg.seed, int(episode), 2]))
        self.noise = TaxelNoise(
            gaussian_std_n=cfg.taxel_noise_std_n, impulse_prob=cfg.taxel_impulse_prob,
            impulse_n=cfg.taxel_impulse_n, seed=np.random.SeedSequence([cfg.seed, int(episode), 8]),
        )  # fmt: skip
        self.kalman = TaxelKalman(
            process_std_n=cfg.kalman_process_std_n, measurement_std_n=cfg.kalman_measurement_std_n
        )
        self._tick_n = 0
        self._rate = np.zeros(6)
        self._left = 0
        self._raw = self._filtered = None
        self._hist: deque[np.ndarray] = deque(maxlen=int(history_samples))

        sc.randomise(int(episode))
        self.draw = draw = sc_mod.caec_draw(cfg, int(episode))
        # the reference: the face at the target pose, nominal grasp, at rest
        pt, Rt = sc.target_pose()
        sc.teleport_pose(pt, Rt)
        p_ref, R_ref = sc.tool_pose()
        pf, Rf = sc.tcp_pose()
        off_R, off_p = R_ref.T @ Rf, R_ref.T @ (pf - p_ref)
        for _ in range(cfg.tactile_window * self._per_taxel):
            self._tick()
        self.reference = None
        if render:
            self.reference = np.concatenate([self._shoot(), self._tactile()])
        # the incidental collision, then the approach to the disturbed start (as an episode)
        sc.set_grasp_offset(draw.grasp_kick)
        R = Rt @ sc_mod.rotmat_deg(draw.start_deg)
        R_tool = R @ off_R.T
        start = np.asarray(draw.start_mm, dtype=float) + np.array([*cal, 0.0])
        p_cmd = pt + start * 1e-3 - R_tool @ off_p
        p_cmd[2] = max(p_cmd[2], p_ref[2] - cfg.press_mm * 1e-3)
        top = p_cmd + np.array([0.0, 0.0, cfg.approach_mm * 1e-3])
        sc.teleport_tcp(top, R_tool, q0=Q_HOME)  # tares the wrench in free air
        n_app = max(1, int(round(sc_mod.APPROACH_S * self.sample_rate)))
        for j in range(n_app):
            sc.command_pose(top + (p_cmd - top) * min(1.0, 1.5 * (j + 1) / n_app), R_tool)
            self._tick()
        for _ in range(max(1, int(round(settle_s * self.sample_rate)))):
            self._tick()
        self._p0, self._R0 = p_cmd.copy(), R_tool.copy()  # the believed target
        self._hist.clear()
        self._hist.append(self._wrench.copy())
        self.start_deviation = self.true_deviation()

    # ---- physics ------------------------------------------------------------------------
    def _tick(self) -> None:
        sc = self.scene
        if self._left > 0:
            p, R = sc.commanded_pose()
            dR = Rotation.from_rotvec(self._rate[3:]).as_matrix()
            sc.command_pose(p + self._rate[:3], R @ dR)
            self._left -= 1
        sc.step(1.0 / self.sample_rate)
        self._tick_n += 1
        if self._tick_n % self._per_taxel == 0:  # 125 Hz
            self._raw = self.noise(sc.taxels())
            self._filtered = self.kalman.update(self._raw)
        self._wrench = sc.wrench()
        self._hist.append(self._wrench.copy())

    def step(self, seconds: float) -> None:
        """Run for ``seconds`` (whole ticks, at least one)."""
        for _ in range(max(1, int(round(float(seconds) * self.sample_rate)))):
            self._tick()

    def protective_stop(self) -> None:
        """Protective stop (called by the safety layer): the motion still in flight is
        dropped and the impedance reference moves to where the tool is, so the arm holds
        there without a press's spring preload and the retraction starts from it.

        The reference is the tool's nominal TCP (site ``tcp``, the frame
        :meth:`~assemblykit.sim.caec.CaecScene.command_pose` commands and :meth:`pose`
        reads), not the female's face (:meth:`~assemblykit.sim.caec.CaecScene.tcp_pose`,
        in-grasp offset included): re-anchoring to the face would command the grasp
        offset as a step. Kinematics are refreshed first (after ``mj_step`` the site
        frames are one physics step old)."""
        import mujoco

        sc = self.scene
        mujoco.mj_forward(sc.model, sc.data)
        p, R = sc.tool_pose()
        sc.command_pose(p, R)
        self._rate = np.zeros(6)
        self._left = 0

    def move_pose_relative(self, delta6: Any) -> None:
        """Shift the commanded tool pose by ``(dx, dy, dz [mm], drx, dry, drz [rad])`` (the
        rotation in the tool frame) over the next control cycle."""
        d = np.asarray(delta6, dtype=float).reshape(6)
        pending = self._rate * self._left
        total = pending + np.concatenate([d[:3] * 1e-3, d[3:]])
        self._rate = total / self._motion_ticks
        self._left = self._motion_ticks

    def move_relative(self, delta_mm: Any) -> None:
        self.move_pose_relative(
            np.concatenate([np.asarray(delta_mm, float).reshape(3), np.zeros(3)])
        )

    # ---- readings -----------------------------------------------------------------------
    def pose(self) -> np.ndarray:
        """Tool pose in the believed frame: x, y, z [mm] (world axes), rotation vector of
        ``R_start^T R_tool`` [rad]."""
        p, R = self.scene.tool_pose()
        rv = Rotation.from_matrix(self._R0.T @ R).as_rotvec()
        return np.concatenate([(p - self._p0) * 1e3, rv])

    def true_deviation(self) -> np.ndarray:
        """The face's deviation from the target (6,) [mm, deg] (reports only)."""
        return self.scene.deviation()

    def contact_force(self) -> np.ndarray:
        """Force (3,) [N] the male exerts on the female (reports and figures only)."""
        return self.scene.contact_force()

    def mated(self) -> bool:
        return bool(self.scene.mated())

    def taxel_frames(self) -> tuple[np.ndarray, np.ndarray]:
        """The newest raw (noisy) and Kalman-filtered taxels (2, 4, 4, 3) [N]."""
        return self._raw.copy(), self._filtered.copy()

    # ---- observation --------------------------------------------------------------------
    def _shoot(self) -> np.ndarray:
        """Camera pair (6, H, W) uint8 as the collection stores it (noise, background)."""
        cfg = self.config
        rgb, masks = self.scene.render_pair(self._sc.CAMERAS, segmentation=cfg.remove_background)
        if cfg.pixel_noise > 0:
            rgb = np.clip(rgb + self._pix.normal(0, cfg.pixel_noise, rgb.shape), 0, 255).astype(np.uint8)  # fmt: skip
        if cfg.remove_background:
            rgb = rgb * (masks > 0)[..., None].astype(np.uint8)
        return np.transpose(rgb, (0, 3, 1, 2)).reshape(-1, rgb.shape[1], rgb.shape[2])

    def _tactile(self) -> np.ndarray:
        from assemblykit.sim.tactile import tactile_image

        return tactile_image(self._filtered, size=self.config.height)

    def observation(self) -> np.ndarray:
        """The (18, H, W) uint8 model input in the dataset's channel order."""
        if self.reference is None:
            raise ConfigError("observation() needs render=True (the reference)")
        cur = np.concatenate([self._shoot(), self._tactile()])
        return self._sc.stack_observation(self.reference, cur)

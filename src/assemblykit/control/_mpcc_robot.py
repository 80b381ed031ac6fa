"""The MPCC twin (:mod:`assemblykit.sim.mpcc`) behind the Robot protocol, and its start state.

Start state of a trial (seed 003 §3.1, §4.2)
---------------------------------------------
The male sits fixed on the assembly panel; calibration and localisation (homography of the
9-circle board, connector localisation, yaw) tell the robot where it is, and the robot
places the held female ``hover_mm`` above the pin tips there. Seed 003 §4.2 measured that
placement's calibration error: 1.31 mm on x and 1.15 mm on y on average over 50
calibrations (rotation error negligible). Here each axis error is drawn independently as

    |e_axis| = min(|N(0, sigma_axis^2)|, 2.6 mm),   sign uniform,

a half-normal magnitude clipped to the ±2.6 mm range of the paper's data (§4.3.1 / §4.4:
the errors "do not exceed 2.6 mm"), with ``sigma_axis`` solved so that the **clipped**
mean equals the paper's mean exactly (:func:`half_normal_sigma_for_mean`): sigma_x = 1.79
mm, sigma_y = 1.51 mm; 15 % of the x and 8 % of the y draws sit at the cap. (A decreasing
density truncated to [0, 2.6] cannot reach a mean of 1.31 mm, above the uniform's 1.3 mm,
so clipping, which keeps some mass at ±2.6 mm, is used instead of truncation.) About 11 %
of the draws lie within 0.8 mm of the male (radially).

Frames
------
The task frame of :meth:`MpccTwinRobot.pose` is the robot's belief: its origin is the pin-tip
centre where calibration put the male (the start pose minus the hover), z up, mm. The *true*
offset (female face centre minus the actual pin-tip centre, :meth:`true_offset_mm`) starts
at the calibration error and is for reports only; no strategy reads it. Pin tips and the
believed origin share their height (the board's z is exact, seed 003 §3.1.1).

Rendering needs an EGL context in a process where torch was imported first (see
:func:`prepare_render_process`).
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np

from assemblykit.errors import ConfigError

__all__ = [
    "CALIBRATION_ERROR_MEAN_MM",
    "CALIBRATION_ERROR_MAX_MM",
    "MpccTwinRobot",
    "TwinSensors",
    "draw_calibration_errors",
    "half_normal_sigma_for_mean",
    "mpcc_safety_limits",
    "prepare_render_process",
]

#: Mean calibration error per axis (x, y) [mm], seed 003 §4.2.
CALIBRATION_ERROR_MEAN_MM = (1.31, 1.15)
#: Largest error of the paper's data per axis [mm] (seed 003 §4.3.1, §4.4).
CALIBRATION_ERROR_MAX_MM = 2.6


def _clipped_half_normal_mean(sigma: float, cap: float) -> float:
    """E[min(|X|, cap)] for X ~ N(0, sigma^2)."""
    from scipy import stats

    a = cap / sigma
    tail = 2 * stats.norm.sf(a)
    return sigma * math.sqrt(2 / math.pi) * (1 - math.exp(-a * a / 2)) + cap * tail


def half_normal_sigma_for_mean(mean_mm: float, cap_mm: float = CALIBRATION_ERROR_MAX_MM) -> float:
    """``sigma`` of the half-normal whose magnitude clipped at ``cap_mm`` has mean ``mean_mm``."""
    from scipy.optimize import brentq

    if not 0 < mean_mm < cap_mm:
        raise ConfigError(f"mean_mm must be in (0, cap_mm={cap_mm}), got {mean_mm!r}")
    return float(brentq(lambda s: _clipped_half_normal_mean(s, cap_mm) - mean_mm, 1e-6, 1e3))


def draw_calibration_errors(
    n: int,
    rng: Any,
    *,
    mean_mm: tuple[float, float] = CALIBRATION_ERROR_MEAN_MM,
    cap_mm: float = CALIBRATION_ERROR_MAX_MM,
) -> np.ndarray:
    """``n`` placement errors (n, 2) [mm] with per-axis mean ``|e|`` = ``mean_mm`` (module doc)."""
    rng = np.random.default_rng(rng)
    sig = np.array([half_normal_sigma_for_mean(m, cap_mm) for m in mean_mm])
    mag = np.minimum(np.abs(rng.normal(0.0, 1.0, (int(n), 2)) * sig), cap_mm)
    sign = rng.choice([-1.0, 1.0], size=(int(n), 2))
    return mag * sign


def mpcc_safety_limits(max_force_n: float = 40.0, max_step_mm: float = 2.0) -> Any:
    """The MPCC cell's :class:`~assemblykit.control.safety.SafetyLimits` (``assemble mpcc``
    and ``faults``): ``max_force_n``, ``max_step_mm``, a ±10 mm workspace around the
    believed male (z -12..10 mm: the 9.5 mm mate depth and the hover) for the true TCP,
    commands kept 0.3 mm inside it and the measured-pose stop with a 0.1 s horizon.

    Measured on this twin (friction 0.1 and the aligner data's 0.3): the arm's TCP strays
    0.095-0.108 mm sideways from its reference while it moves up or down at 10 mm/s
    (1 mm/s approach, no contact, at the workspace's edges, corners and centre), so a
    commanded target 39 um inside x = -10 mm let the true TCP reach -10.023 mm (slow
    approach) or -10.12 mm (fast approach) in a 3 mm descent; the lateral impedance (4000
    N/m, 300 N s/m) keeps the arm moving after a stop. With these limits neither passes
    the bound (tests/control/test_mpcc_loop.py), and none of the 9 trials of
    ``faults --strategy iterative-alignment`` whose true TCP left the workspace before
    (session 16's run) does."""
    from assemblykit.control.safety import SafetyLimits

    return SafetyLimits(
        max_force_n=max_force_n, max_step_mm=max_step_mm,
        workspace_mm=((-10.0, 10.0), (-10.0, 10.0), (-12.0, 10.0)),
        workspace_margin_mm=0.3, stop_horizon_s=0.1,
    )  # fmt: skip


def prepare_render_process() -> None:
    """Load torch (and its triton) before any EGL context, then select EGL for MuJoCo.

    Measured on this stack: a process that creates MuJoCo's EGL context (Mesa's llvmpipe, an
    LLVM) and then imports torch segfaults; the other order works. ``MUJOCO_GL`` must be set
    before ``mujoco`` is first imported: the trial runner sets it in the parent before it
    spawns workers, and this call sets it when it is missing.
    """
    import torch  # noqa: F401
    import torch._dynamo  # noqa: F401  (loads triton's LLVM now, before EGL's)

    from assemblykit.sim.mpcc import ensure_offscreen_gl

    ensure_offscreen_gl()


class TwinSensors:
    """The sensor side of the Robot protocol for a 6-joint twin robot holding ``scene``
    (with ``data``), the tared wrench ``_wrench`` and the sample deque ``_hist``."""

    def wrench(self) -> np.ndarray:
        """Tared F/T (6,): environment on the tool, world axes (pressing reads Fz > 0)."""
        return self._wrench.copy()

    def joint_torques(self) -> tuple[np.ndarray, np.ndarray]:
        """(constraint torques, actuator torques) of the 6 arm joints [N·m]."""
        d = self.scene.data
        return d.qfrc_constraint[:6].copy(), d.qfrc_actuator[:6].copy()

    def history(self, n: int) -> np.ndarray:
        rows = list(self._hist)[-int(n) :]
        out = np.zeros((6, int(n)))
        if rows:
            out[:, -len(rows) :] = np.asarray(rows).T
        return out

    def time(self) -> float:
        return float(self.scene.data.time)

    def sensor_time(self) -> float:
        return float(self.scene.data.time)


class MpccTwinRobot(TwinSensors):
    """The MPCC twin as a :class:`~assemblykit.control.robot.Robot` with cameras and a ring.

    Parameters
    ----------
    scene : MpccScene
        A compiled scene (reused across trials of a worker; this call re-randomises and
        resets it).
    episode : int
        Randomisation draw (:func:`assemblykit.sim.mpcc.episode_draw`).
    calibration_error_mm : (float, float)
        Placement error of the start pose [mm] (see the module docstring).
    render : bool, default True
        Render the reference pair at the aligned pose (needs GL); :meth:`images` needs it.
    seed : int or None
        Pixel-noise generator seed.
    sample_rate : float, default 500
        Sensor ticks per second (each runs ``1 / (sample_rate * timestep)`` physics steps).
    motion_ticks : int, default 10
        A relative move is interpolated over this many ticks (one 20 ms cycle), as an
        arm's motion planner would, instead of stepping the impedance reference.
    settle_s : float, default 0.05
        Rest at the start pose before the wrench is tared.
    history_samples : int, default 512

    Attributes
    ----------
    reference : ndarray (3m, H, W) uint8 or None
        The standard image pair at the aligned pose (seed 003 §3.2.1).
    calibration_error_mm : ndarray (2,)
    """

    channel_names = ("fx", "fy", "fz", "mx", "my", "mz")

    def __init__(
        self,
        scene: Any,
        *,
        episode: int,
        calibration_error_mm: tuple[float, float] = (0.0, 0.0),
        render: bool = True,
        seed: int | None = None,
        sample_rate: float = 500.0,
        motion_ticks: int = 10,
        settle_s: float = 0.05,
        history_samples: int = 512,
    ):
        import mujoco

        from assemblykit.sim._ur5e import Q_HOME

        self._mj = mujoco
        self.scene = sc = scene
        self.config = cfg = scene.config
        dt = float(scene.model.opt.timestep)
        self._substeps = max(1, int(round(1.0 / (float(sample_rate) * dt))))
        self.sample_rate = 1.0 / (self._substeps * dt)
        self._motion_ticks = max(1, int(motion_ticks))
        self._noise = np.random.default_rng(seed)
        self._need_mask = bool(cfg.masks or cfg.remove_background)
        self.calibration_error_mm = np.asarray(calibration_error_mm, dtype=float).reshape(2)
        if not np.isfinite(self.calibration_error_mm).all():
            raise ConfigError(f"calibration_error_mm must be finite, got {calibration_error_mm!r}")

        sc.randomise(int(episode))
        mujoco.mj_resetData(sc.model, sc.data)
        sc.command_ring(0.0)
        aligned = sc.aligned_tcp()
        self.reference = None
        self.reference_masks = None
        if render:
            sc.teleport_tcp(aligned, q0=Q_HOME)
            self.reference, self.reference_masks = self._shoot()
        err_m = np.array([*self.calibration_error_mm, 0.0]) * 1e-3
        start = aligned + err_m
        sc.teleport_tcp(start, q0=Q_HOME)
        # the believed pin-tip centre: where calibration placed the female, minus the hover
        self._origin = start - np.array([0.0, 0.0, cfg.hover_mm * 1e-3])
        self._goal = sc.commanded_tcp()
        self._rate = np.zeros(3)
        self._left = 0
        self._tare = np.zeros(6)
        self._hist: deque[np.ndarray] = deque(maxlen=int(history_samples))
        n = max(1, int(round(settle_s * self.sample_rate)))
        raw = np.empty((n, 6))
        for i in range(n):
            self._tick()
            raw[i] = self._wrench
        self._tare = raw.mean(axis=0)
        self._wrench = raw[-1] - self._tare
        self._hist.clear()
        self._hist.append(self._wrench.copy())
        self.start_offset_mm = self.true_offset_mm()

    # ---- physics ------------------------------------------------------------------------
    def _tick(self) -> None:
        sc = self.scene
        if self._left > 0:
            sc.command_tcp(sc.commanded_tcp() + self._rate)
            self._left -= 1
        self._mj.mj_step(sc.model, sc.data, nstep=self._substeps)
        self._wrench = sc.wrench() - self._tare
        self._hist.append(self._wrench.copy())

    def step(self, seconds: float) -> None:
        """Run for ``seconds`` (whole sensor ticks, at least one)."""
        for _ in range(max(1, int(round(float(seconds) * self.sample_rate)))):
            self._tick()

    def move_relative(self, delta_mm: Any) -> None:
        """Shift the commanded TCP by ``delta_mm`` (3,) [mm] over the next ``motion_ticks``."""
        d = np.asarray(delta_mm, dtype=float).reshape(3) * 1e-3
        remaining = self._rate * self._left
        self._goal = self.scene.commanded_tcp() + remaining + d
        self._rate = (remaining + d) / self._motion_ticks
        self._left = self._motion_ticks

    def protective_stop(self) -> None:
        """Protective stop (called by the safety layer): the motion still in flight is
        dropped and the impedance target is moved to the measured TCP position (the arm
        holds where it is, without a press's spring preload); the retraction starts
        there."""
        here = self.scene.tcp_position()
        self.scene.command_tcp(here)
        self._goal = here.copy()
        self._rate = np.zeros(3)
        self._left = 0

    def turn_ring(self, angle_rad: float) -> None:
        """Target angle of the coupling ring's servo [rad] (the fastening turn)."""
        a = float(angle_rad)
        if not math.isfinite(a):
            raise ConfigError(f"turn_ring: angle must be finite, got {angle_rad!r}")
        self.scene.command_ring(a)

    def ring_angle(self) -> float:
        return self.scene.ring_angle()

    # ---- readings -----------------------------------------------------------------------
    def pose(self) -> np.ndarray:
        """TCP x, y, z [mm] in the believed task frame, rotation vector [rad] from R_TCP."""
        from assemblykit.sim.mpcc import R_TCP

        sc = self.scene
        p = (sc.tcp_position() - self._origin) * 1e3
        r = R_TCP.T @ sc.tcp_rotation()
        ang = math.acos(max(-1.0, min(1.0, (np.trace(r) - 1) / 2)))
        axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
        rv = axis * (ang / (2 * math.sin(ang))) if ang > 1e-9 else axis / 2
        return np.concatenate([p, rv])

    def true_offset_mm(self) -> np.ndarray:
        """Female face centre minus the actual pin-tip centre (3,) [mm] (reports only)."""
        return self.scene.offset_mm()

    # ---- cameras ------------------------------------------------------------------------
    def _shoot(self) -> tuple[np.ndarray, np.ndarray | None]:
        """Camera pair as the dataset stores it: (3m, H, W) uint8, noise and background as
        the collection config says, plus the masks (m, H, W) when rendered."""
        cfg = self.config
        rgb, masks = self.scene.render_pair(segmentation=self._need_mask)
        if cfg.pixel_noise > 0:
            noisy = rgb + self._noise.normal(0, cfg.pixel_noise, rgb.shape)
            rgb = np.clip(noisy, 0, 255).astype(np.uint8)
        if cfg.remove_background:
            rgb = rgb * (masks > 0)[..., None].astype(np.uint8)
        chw = np.transpose(rgb, (0, 3, 1, 2)).reshape(-1, rgb.shape[1], rgb.shape[2])
        return chw, masks

    def images(self) -> np.ndarray:
        """The current (deviation) image pair (3m, H, W) uint8, [cam_x RGB, cam_y RGB]."""
        return self._shoot()[0]

    def raw_frames(self) -> tuple[np.ndarray, np.ndarray]:
        """Noise-free RGB (m, H, W, 3) and segmentation masks (m, H, W) (figures)."""
        rgb, masks = self.scene.render_pair(segmentation=True)
        return rgb, masks

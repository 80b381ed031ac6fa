"""The digital twin behind the :class:`~assemblykit.control.robot.Robot` protocol.

:class:`PegTwinRobot` is the peg-in-hole scene of :mod:`assemblykit.sim.peg` (the iiwa
14-like arm under Cartesian impedance, the plate with its chamfered square hole, the same
per-episode randomisation and sensor models as the data collection) stepped online: each
sensor tick (``record_hz``, 500 Hz) runs ``substeps`` physics steps, reads the joint torques
and the wrist F/T through the sensor error models (:meth:`SensorModel.additive_errors` +
:meth:`SensorModel.digitise`, which equal the offline ``apply`` for the same draws), computes
``tau_ext`` with the contact-free inverse dynamics as the collection does, and appends the
20 channels of seed 001 Eq. 1 to a history buffer. ``move_relative`` shifts the Cartesian
impedance target; the physics (contact stiffness, friction, arm compliance) decides where
the TCP goes.

The start state of a trial is the collection's: the TCP at rest ``approach_height_mm`` above
the plate at the commanded start error, tool down; the F/T sensor is tared on
``settle_ms`` of free-air readings before the first cycle. The task frame is the nominal
hole's top centre (``PegConfig.hole_xyz_m``); the *actual* hole carries the episode's
random position error, and the peg its random grasp offset, so ``true_error_mm`` (peg axis
minus hole centre) differs from the commanded start by both, as in the dataset's targets.

The BtB connector twin behind the same protocol is
:class:`~assemblykit.control._btb_robot.BtbTwinRobot` (one 1 kHz sample per step).

Private helpers of :mod:`assemblykit.sim.peg` (``_build_spec``, ``_draw``,
``_sensor_models``) are used so that the scene is the collection's, not a copy.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from assemblykit.control._gl import ensure_offscreen_gl
from assemblykit.control.robot import history_window
from assemblykit.errors import ConfigError

__all__ = ["PegTwinRobot", "ensure_offscreen_gl"]


class PegTwinRobot:
    """The peg-in-hole twin as a :class:`~assemblykit.control.robot.Robot`.

    Parameters
    ----------
    config : PegConfig
        Scene, randomisation ranges and sensor settings (the dataset's config, or one with
        the hole moved for the generalisation check).
    episode : int
        Index of the randomisation draw (friction, stiffness, hole and grasp errors, sensor
        errors), ``SeedSequence([config.seed, episode])`` as in the collection.
    start_mm : (x, y)
        Commanded start error in the plate plane [mm].
    max_seconds : float, default 30
        Longest run after the settle (sensor errors are drawn for this long).
    history_samples : int, default 512
        Samples kept for :meth:`history`.
    motion_ticks : int, default 10
        A relative move is interpolated linearly over this many sensor ticks (10 = one
        20 ms cycle), as the arm's motion planner would, instead of a step of the
        impedance target (which would kick the peg into stick-slip).
    """

    def __init__(
        self,
        config: Any,
        *,
        episode: int,
        start_mm: tuple[float, float],
        max_seconds: float = 30.0,
        history_samples: int = 512,
        motion_ticks: int = 10,
    ):
        import mujoco

        from assemblykit.sim import peg as P

        if not isinstance(config, P.PegConfig):
            raise ConfigError(f"PegTwinRobot needs a PegConfig, got {type(config).__name__}")
        self.config = cfg = config
        self.channel_names = tuple(P.EQ1_CHANNELS)
        self.sample_rate = float(cfg.record_hz)
        self._mj = mujoco
        draw, rng = P._draw(cfg, int(episode))
        self.draw = draw
        self.model = P._build_spec(cfg, draw, with_plate=True).compile()
        self.data = mujoco.MjData(self.model)
        self.free = P._build_spec(cfg, None, with_plate=False).compile()
        self.free.opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_INVDISCRETE)
        self.fdata = mujoco.MjData(self.free)
        m = self.model
        self._tcp = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tcp")
        self._peg = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "peg")
        self._plate = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "plate")
        self._adr_f = m.sensor_adr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, "ft_force")]
        self._adr_t = m.sensor_adr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, "ft_torque")]
        self._n = P.N_JOINTS
        self._cart = slice(self._n, self._n + 6)
        self._hole = np.asarray(cfg.hole_xyz_m, dtype=float)
        off = np.asarray(start_mm, dtype=float) / 1000.0
        z_app = cfg.approach_height_mm / 1000.0
        start = np.array([self._hole[0] + off[0], self._hole[1] + off[1], self._hole[2] + z_app])
        self._scratch = mujoco.MjData(m)
        q0 = P.solve_ik(m, self._scratch, self._tcp, start, P.TCP_ORIENTATION, P.Q_SEED)
        self.data.qpos[: self._n] = q0
        self.data.ctrl[: self._n] = q0
        self._cmd = np.array([off[0], off[1], z_app, 0.0, 0.0, 0.0])
        self._goal = self._cmd[:3].copy()
        self._rate = np.zeros(3)
        self._left = 0
        self._motion_ticks = max(1, int(motion_ticks))
        self.data.ctrl[self._cart] = self._cmd
        mujoco.mj_forward(m, self.data)
        self.start_error_mm = self.true_error_mm()

        jt, ft = P._sensor_models(cfg)
        self._jt, self._ft = jt, ft
        n_settle = max(1, int(round(cfg.settle_ms / 1000.0 * cfg.record_hz)))
        self._max_ticks = n_settle + int(np.ceil(max_seconds * cfg.record_hz)) + 1
        t_s = np.arange(self._max_ticks) / cfg.record_hz
        if cfg.sensor_noise:
            self._e_jt = jt.additive_errors(t_s, self._n, rng)
            self._e_ft = ft.additive_errors(t_s, 6, rng)
        else:
            self._e_jt = np.zeros((self._max_ticks, self._n))
            self._e_ft = np.zeros((self._max_ticks, 6))
        self._k = 0
        self._tare = np.zeros(6)
        self._hist: deque[np.ndarray] = deque(maxlen=int(history_samples))
        self._t_sensor = 0.0
        self._wrench = np.zeros(6)
        self._tau_in = np.zeros(self._n)
        self._tau_ext = np.zeros(self._n)
        raw = np.empty((n_settle, 6))
        for i in range(n_settle):  # rest at the approach position; tare on it
            raw[i] = self._tick()
        self._tare = raw.mean(axis=0)
        self._wrench = raw[-1] - self._tare
        self._hist.clear()
        self._hist.append(self._row())
        self._t0 = float(self.data.time)

    # ---- physics ------------------------------------------------------------------------
    def _tick(self) -> np.ndarray:
        """One sensor period; returns the raw (untared) wrench reading."""
        mj, m, d = self._mj, self.model, self.data
        if self._k >= self._max_ticks:
            raise ConfigError(
                "PegTwinRobot ran past max_seconds; build it with a larger max_seconds"
            )
        if self._left > 0:
            self._left -= 1
            self._cmd[:3] = self._goal if self._left == 0 else self._cmd[:3] + self._rate
            d.ctrl[self._cart] = self._cmd
        sub = self.config.substeps
        if sub > 1:
            mj.mj_step(m, d, sub - 1)
        qpos = d.qpos[: self._n].copy()
        qvel = d.qvel[: self._n].copy()
        mj.mj_step(m, d)
        sd = d.sensordata
        k = self._k
        tau = self._jt.digitise(sd[: self._n] + self._e_jt[k])
        w = -np.concatenate([sd[self._adr_f : self._adr_f + 3], sd[self._adr_t : self._adr_t + 3]])
        raw = self._ft.digitise(w + self._e_ft[k])
        f = self.fdata
        f.qpos[: self._n] = qpos
        f.qvel[: self._n] = qvel
        f.qacc[: self._n] = d.qacc[: self._n]
        mj.mj_inverse(self.free, f)
        self._tau_in = tau
        self._tau_ext = tau - f.qfrc_inverse[: self._n]
        self._wrench = raw - self._tare
        self._t_sensor = float(d.time)
        self._k += 1
        self._hist.append(self._row())
        return raw

    def _row(self) -> np.ndarray:
        return np.concatenate([self._tau_ext, self._tau_in, self._wrench])

    # ---- Robot protocol -----------------------------------------------------------------
    def pose(self) -> np.ndarray:
        from assemblykit.sim.peg import TCP_ORIENTATION, _rotvec

        p = (self.data.site_xpos[self._tcp] - self._hole) * 1000.0
        r = _rotvec(self.data.site_xmat[self._tcp].reshape(1, 3, 3) @ TCP_ORIENTATION.T)[0]
        return np.concatenate([p, r])

    def wrench(self) -> np.ndarray:
        return self._wrench.copy()

    def joint_torques(self) -> tuple[np.ndarray, np.ndarray]:
        return self._tau_ext.copy(), self._tau_in.copy()

    def history(self, n: int) -> np.ndarray:
        return history_window(self._hist, n)  # right after the settle: the oldest repeated

    def time(self) -> float:
        return float(self.data.time) - self._t0

    def sensor_time(self) -> float:
        return self._t_sensor - self._t0

    def move_relative(self, delta_mm: Any) -> None:
        delta = np.asarray(delta_mm, dtype=float)[:3] / 1000.0
        self._goal = self._goal + delta
        self._left = self._motion_ticks
        self._rate = (self._goal - self._cmd[:3]) / self._motion_ticks
        if abs(delta[0]) + abs(delta[1]) > 0:
            self._set_posture(self._goal)

    def protective_stop(self) -> None:
        """Protective stop (called by the safety layer): the motion still in flight is
        dropped and the impedance target moves to where the TCP is (the Cartesian
        actuators' measured displacement), so the arm holds there without a press's spring
        preload and the retraction starts from it. Holding the command instead left the
        peg pressing 38-39 N after a stop under actuator lag, and contact chatter during the
        retraction then pushed it past 40 N."""
        self._mj.mj_forward(self.model, self.data)
        self._cmd[:3] = self.data.actuator_length[self._cart][:3]
        self.data.ctrl[self._cart] = self._cmd
        self._goal = self._cmd[:3].copy()
        self._rate = np.zeros(3)
        self._left = 0

    def _set_posture(self, goal: np.ndarray) -> None:
        """Elbow (null-space) servo targets: the collection's IK posture for ``goal``.

        The 7-DoF arm is redundant; the collection put the arm at the IK solution pulled
        towards ``Q_SEED`` for every position, and joint torques depend on the whole
        posture, so the closed loop resolves the redundancy the same way (as a real
        controller's null-space posture task would) instead of letting the elbow drift.
        """
        from assemblykit.sim import peg as P

        target = self._hole + goal
        q = P.solve_ik(self.model, self._scratch, self._tcp, target, P.TCP_ORIENTATION, P.Q_SEED)
        self.data.ctrl[: self._n] = q

    def step(self, seconds: float) -> None:
        for _ in range(max(1, int(round(seconds * self.sample_rate)))):
            self._tick()

    # ---- ground truth (reports only; a strategy never sees it) ---------------------------
    def true_error_mm(self) -> np.ndarray:
        """Peg axis minus actual hole centre in the plate plane [mm]."""
        peg = self.data.geom_xpos[self._peg][:2]
        hole = self.data.xpos[self._plate][:2]
        return (peg - hole) * 1000.0

    def render(self, renderer: Any) -> np.ndarray:
        """An RGB frame of the scene from a camera looking at the hole (``mujoco.Renderer``)."""
        cam = self._mj.MjvCamera()
        cam.lookat[:] = self._hole
        cam.distance, cam.azimuth, cam.elevation = 0.18, 150.0, -12.0
        renderer.update_scene(self.data, camera=cam)
        return renderer.render()

"""Replay of a taught trajectory on the twin arm, with tracking RMSE and IAE.

The twin is the URDF compiled by MuJoCo with a position servo on every joint (stiffness
``kp``, damping ``kv``, torque limited to the motor's rated torque) and the arm's own weight
compensated (body ``gravcomp``: the controller knows the arm's model, as the seed's
teaching mode does). A payload — a filled piping bag on the nozzle — is a point mass the
controller does *not* know.

Two modes, both at the recording's 100 Hz:

``joint``      joint-space playback: each period commands the recorded joint angles (what
               the seed's trajectory replay does through ros2_control).
``cartesian``  Cartesian tracking through IK: the recorded tcp poses are solved to joint
               angles by damped least squares (warm-started along the path), and a task-space
               integral term adds ``J^+ (p_taught - p_measured)`` each period, so a steady sag
               under an unknown payload is worked off.

Errors are between the taught tcp positions (the CSV's x, y, z) and the twin's tcp at the
end of each period: RMSE in mm and IAE = sum |e| dt in mm s (seed 004 §4.4 names both as
missing from the paper).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from assemblykit.errors import ConfigError, DataError
from assemblykit.teach.arm import load_arm, urdf_text
from assemblykit.teach.kinematics import pose_matrix, track_poses

MODES = ("joint", "cartesian")
#: Servo stiffness (N m / rad) and damping (N m s / rad) per joint.
DEFAULT_KP = (400.0, 400.0, 120.0, 120.0, 30.0, 30.0)
DEFAULT_KV = (25.0, 25.0, 4.0, 4.0, 0.6, 0.6)


@dataclasses.dataclass(frozen=True)
class ReplayResult:
    """Tracking of one replay."""

    mode: str
    payload_kg: float
    rmse_mm: float
    iae: float  # mm s
    max_error_mm: float
    tcp: np.ndarray  # (n, 3) m, the twin's tcp positions

    def summary(self) -> dict[str, Any]:
        return {
            "mode": self.mode,
            "payload_kg": self.payload_kg,
            "rmse_mm": self.rmse_mm,
            "iae": self.iae,
            "iae_units": "mm s",
            "max_error_mm": self.max_error_mm,
        }


def build_twin_spec(
    *,
    payload_kg: float = 0.0,
    payload_offset: float = 0.03,
    kp: tuple[float, ...] = DEFAULT_KP,
    kv: tuple[float, ...] = DEFAULT_KV,
    timestep: float = 0.002,
):
    """MjSpec of the teaching arm from the shipped URDF, with joint servos and a payload.

    Parameters
    ----------
    payload_kg : float
        Point mass below the nozzle (not gravity-compensated).
    payload_offset : float
        Its distance from the tcp along the nozzle (m).
    kp, kv : 6 floats
        Servo stiffness and damping.
    timestep : float
        Physics step (s); the control period is the recording's.
    """
    import mujoco

    from assemblykit.teach.motor import motor

    if payload_kg < 0:
        raise ConfigError(f"payload_kg must be >= 0, got {payload_kg}")
    spec = mujoco.MjSpec.from_string(urdf_text())
    spec.option.timestep = timestep
    # implicit in the servo damping: stiff servos stay stable at a 2 ms step
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    for body in spec.bodies:
        if body.name.startswith("link"):
            body.gravcomp = 1.0
    if payload_kg > 0:
        tcp = spec.body("tcp")
        load = tcp.add_body(name="payload", pos=[0.0, 0.0, payload_offset])
        load.mass = payload_kg
        load.inertia = [1e-5, 1e-5, 1e-5]
    # PD with velocity feed-forward, tau = kp (q_ref - q) + kv (qd_ref - qd): a position
    # servo (actuators 0..5, ctrl = q_ref) beside a velocity servo (6..11, ctrl = qd_ref)
    joints = list(spec.joints)
    for kind in ("position", "velocity"):
        for j, joint in enumerate(joints):
            act = spec.add_actuator(
                name=f"{kind}{j + 1}", trntype=mujoco.mjtTrn.mjTRN_JOINT, target=joint.name
            )
            if kind == "position":
                act.set_to_position(kp=float(kp[j]))
            else:
                act.set_to_velocity(kv=float(kv[j]))
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
            act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
            rated = motor(j).rated_torque
            act.forcerange = [-rated, rated]
    return spec


def replay(
    demo: str | Path | dict[str, np.ndarray],
    *,
    mode: str = "joint",
    payload_kg: float = 0.0,
    integral_gain: float = 0.3,
    settle_s: float = 0.5,
    timestep: float = 0.002,
) -> ReplayResult:
    """Play a taught trajectory back on the twin and measure how well the tcp follows it.

    Parameters
    ----------
    demo : path or dict of column arrays
        A demonstration CSV (raw or trimmed) or its columns (:func:`read_demo_csv`).
    mode : {"joint", "cartesian"}
    payload_kg : float
    integral_gain : float
        Cartesian mode: share of the tcp position error fed back per period.
    settle_s : float
        Hold the first pose this long before the clock starts (the arm at rest on it).
    timestep : float
        Physics step (s).
    """
    import mujoco

    from assemblykit.teach.demonstrations import JOINT_COLUMNS, read_demo_csv

    if mode not in MODES:
        raise ConfigError(f"mode must be one of {MODES}, got {mode!r}")
    table = read_demo_csv(demo) if isinstance(demo, str | Path) else demo
    missing = [c for c in JOINT_COLUMNS["rad"] + ["x", "y", "z"] if c not in table]
    if missing:
        raise DataError(f"replay needs joint angles and tcp positions; missing columns {missing}")
    q_taught = np.column_stack([table[c] for c in JOINT_COLUMNS["rad"]])
    p_taught = np.column_stack([table["x"], table["y"], table["z"]])
    t = np.asarray(table["timestamp"], dtype=float)
    period = float(np.median(np.diff(t))) if len(t) > 1 else 0.01
    arm = load_arm()
    if mode == "cartesian":
        pose = np.column_stack([p_taught, table["roll"], table["pitch"], table["yaw"]])
        q_ref, _ = track_poses(arm, pose_matrix(pose), q_taught[0])
    else:
        q_ref = q_taught
    qd_ref = np.gradient(q_ref, period, axis=0) if len(q_ref) > 1 else np.zeros_like(q_ref)
    model = build_twin_spec(payload_kg=payload_kg, timestep=timestep).compile()
    data = mujoco.MjData(model)
    tcp_id = model.body("tcp").id
    n_sub = max(1, int(round(period / timestep)))
    nj = arm.n_joints
    data.qpos[:] = q_ref[0]
    data.ctrl[:nj] = q_ref[0]
    data.ctrl[nj:] = 0.0
    correction = np.zeros(nj)
    jacp = np.zeros((3, model.nv))

    def integrate(aim: np.ndarray) -> None:
        # task-space integral action through the damped pseudo-inverse at the measured pose
        err = aim - data.xpos[tcp_id]
        mujoco.mj_jacBody(model, data, jacp, None, tcp_id)
        J = jacp[:, :nj]
        correction[:] += integral_gain * J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(3), err)

    for _ in range(int(round(settle_s / period))):
        if mode == "cartesian":
            integrate(p_taught[0])
        data.ctrl[:nj] = q_ref[0] + correction
        for _ in range(n_sub):
            mujoco.mj_step(model, data)
    out = np.empty((len(q_ref), 3))
    for k in range(len(q_ref)):
        if mode == "cartesian" and k > 0:
            integrate(p_taught[k - 1])  # the tcp now should be where the last period aimed
        data.ctrl[:nj] = q_ref[k] + correction
        data.ctrl[nj:] = qd_ref[k]
        for _ in range(n_sub):
            mujoco.mj_step(model, data)
        out[k] = data.xpos[tcp_id]
    e = np.linalg.norm(out - p_taught, axis=1) * 1e3
    return ReplayResult(
        mode=mode,
        payload_kg=float(payload_kg),
        rmse_mm=float(np.sqrt(np.mean(e**2))),
        iae=float(e.sum() * period),
        max_error_mm=float(e.max()),
        tcp=out,
    )


def replay_report(
    demo: str | Path, *, payload_kg: float = 0.5, modes: tuple[str, ...] = MODES
) -> dict[str, Any]:
    """``{mode: {"no_payload": summary, "payload": summary}}`` for ``teach replay --json``."""
    from assemblykit.teach.demonstrations import read_demo_csv

    table = read_demo_csv(demo)
    out: dict[str, Any] = {"demo": str(demo), "payload_kg": payload_kg}
    for mode in modes:
        out[mode] = {
            "no_payload": replay(table, mode=mode).summary(),
            "payload": replay(table, mode=mode, payload_kg=payload_kg).summary(),
        }
    return out


__all__ = ["MODES", "ReplayResult", "build_twin_spec", "replay", "replay_report"]

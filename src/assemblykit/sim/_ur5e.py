"""A Universal Robots UR5e-like 6-DoF arm built in code with :class:`mujoco.MjSpec`.

Nothing is downloaded: the arm is assembled from the published figures.

Kinematics: UR's own DH parameters of the UR5e (Universal Robots, "DH parameters for
calculations of kinematics and dynamics"):

====  ========  =========  ========
 i     a [m]     d [m]      alpha
====  ========  =========  ========
 1     0         0.1625     pi/2
 2    -0.425     0          0
 3    -0.3922    0          0
 4     0         0.1333     pi/2
 5     0         0.0997    -pi/2
 6     0         0.0996     0
====  ========  =========  ========

Each link body sits at the DH frame ``i - 1`` and turns about its z axis (the hinge); the
next body is placed by ``Tz(d_i) Tx(a_i) Rx(alpha_i)``, so the forward kinematics is the DH
product with ``theta_i = q_i`` (UR's zero: the arm stretched out horizontally). The flange
frame is DH frame 6 (z out of the tool flange). Joint limits (UR5e data sheet): ±360° on
every joint; speed limits 180°/s; rated torques 150 N·m (base, shoulder, elbow: size-3
joints) and 28 N·m (wrists: size-1 joints) clamp the actuation together with the gravity
compensation (``actfrcrange``). Masses (UR's dynamics table) 3.761, 8.058, 2.846, 1.37, 1.3,
0.365 kg with UR's centres of mass; the inertia tensors are those of solid spheres of radius
``_GYRATION`` (approximate, not UR's identified values), the reflected rotor inertias
(``armature``) plausible values for harmonic drives of ratio ~100. Treat the dynamics as
"UR5e-like": the right size and reach, not an identified model.

Control (:func:`add_ur5e`): gravity compensation computed by the simulator from the model
(``actuatorgravcomp``), and a Cartesian impedance at the TCP added by the scene
(:func:`assemblykit.sim.iiwa.add_cartesian_impedance`, a spring-damper ``J^T (K e - D v)``
to a mocap reference frame): a 6-DoF arm has no null space, so the six Cartesian springs
hold the whole posture. Poses are reached by damped-least-squares inverse kinematics
through the model's site Jacobian (:func:`solve_ik`).
"""

from __future__ import annotations

import mujoco
import numpy as np

__all__ = ["N_JOINTS", "Q_HOME", "UR5E", "add_ur5e", "solve_ik"]

N_JOINTS = 6

UR5E: dict[str, tuple] = {
    "a": (0.0, -0.425, -0.3922, 0.0, 0.0, 0.0),
    "d": (0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996),
    "alpha": (np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0),
    "mass": (3.761, 8.058, 2.846, 1.37, 1.3, 0.365),
    # centre of mass in DH frame i (UR's table) [m]
    "com": (
        (0.0, -0.02561, 0.00193),
        (0.2125, 0.0, 0.11336),
        (0.15, 0.0, 0.0265),
        (0.0, -0.0018, 0.01634),
        (0.0, 0.0018, 0.01634),
        (0.0, 0.0, -0.001159),
    ),
    "range_deg": (360.0,) * 6,
    "velocity_limit_deg": (180.0,) * 6,
    "torque_limit": (150.0, 150.0, 150.0, 28.0, 28.0, 28.0),
    "armature": (0.3, 0.3, 0.2, 0.05, 0.05, 0.05),
    "damping": (2.0, 2.0, 1.0, 0.2, 0.2, 0.2),
    "radius": (0.06, 0.054, 0.045, 0.04, 0.04, 0.032),  # visual link radius [m]
}
_GYRATION = (0.06, 0.12, 0.10, 0.04, 0.04, 0.03)  # sphere radius standing for the inertia [m]

#: Posture with the tool pointing down, TCP axes = world x, -y, -z, at x ~ +0.49 m (rad).
Q_HOME = np.array([np.pi, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, -np.pi / 2])


def _rot_x_quat(angle: float) -> list[float]:
    return [float(np.cos(angle / 2)), float(np.sin(angle / 2)), 0.0, 0.0]


def _rot_x(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def add_ur5e(
    spec: mujoco.MjSpec, *, base_pos: tuple[float, float, float] = (0.0, 0.0, 0.0), prefix: str = ""
) -> mujoco.MjsBody:
    """Add the arm (base, 6 links, flange) with gravity compensation to ``spec``.

    Parameters
    ----------
    spec : mujoco.MjSpec
        Scene to add to (angles are given in radians whatever ``spec.compiler.degree``).
    base_pos : tuple of float
        Base position in the world [m]; the base frame is parallel to the world frame.
    prefix : str
        Prefix of every element name.

    Returns
    -------
    mujoco.MjsBody
        The flange body: origin at the flange centre, z along the flange normal.

    Notes
    -----
    Joints are ``{prefix}joint1..6``, torque sensors (``jointactuatorfrc``) ``{prefix}tau1..6``.
    Arm geoms are visual only (``contype = conaffinity = 0``). No actuators are added: the
    scene adds the Cartesian impedance at its TCP.
    """
    d = UR5E
    base = spec.worldbody.add_body(name=f"{prefix}base", pos=list(base_pos))
    base.add_geom(
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[0.075, 0.045, 0],
        pos=[0, 0, 0.045],
        rgba=[0.3, 0.3, 0.32, 1],
        contype=0,
        conaffinity=0,
        mass=4.0,
    )
    parent = base
    pos, quat = [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]
    for i in range(N_JOINTS):
        a, dd, alpha = d["a"][i], d["d"][i], d["alpha"][i]
        # UR's centre of mass is given in DH frame i; the body frame is frame i-1 turned by q_i
        com = np.array([a, 0.0, dd]) + _rot_x(alpha) @ np.asarray(d["com"][i])
        mass = d["mass"][i]
        inertia = 0.4 * mass * _GYRATION[i] ** 2
        link = parent.add_body(
            name=f"{prefix}link{i + 1}",
            pos=pos,
            quat=quat,
            mass=mass,
            ipos=com.tolist(),
            inertia=[inertia] * 3,
            explicitinertial=True,
            gravcomp=1.0,
        )
        lim = d["range_deg"][i] if spec.compiler.degree else np.deg2rad(d["range_deg"][i])
        link.add_joint(
            name=f"{prefix}joint{i + 1}",
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=[0, 0, 1],
            range=[-lim, lim],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            armature=d["armature"][i],
            damping=d["damping"][i],
            actgravcomp=True,
            actfrclimited=mujoco.mjtLimited.mjLIMITED_TRUE,
            actfrcrange=[-d["torque_limit"][i], d["torque_limit"][i]],
        )
        r = d["radius"][i]
        link.add_geom(
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[r, r, 0],
            rgba=[0.25, 0.45, 0.7, 1],
            contype=0,
            conaffinity=0,
            mass=0,
        )
        if abs(a) + abs(dd) > 1e-6:
            link.add_geom(
                type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                fromto=[0, 0, 0, a, 0, dd],
                size=[0.8 * r, 0, 0],
                rgba=[0.8, 0.8, 0.82, 1],
                contype=0,
                conaffinity=0,
                mass=0,
            )
        spec.add_sensor(
            name=f"{prefix}tau{i + 1}",
            type=mujoco.mjtSensor.mjSENS_JOINTACTFRC,
            objtype=mujoco.mjtObj.mjOBJ_JOINT,
            objname=f"{prefix}joint{i + 1}",
        )
        parent = link
        pos, quat = [a, 0.0, dd], _rot_x_quat(alpha)
    flange = parent.add_body(name=f"{prefix}flange", pos=pos, quat=quat, gravcomp=1.0)
    flange.add_site(name=f"{prefix}flange", size=[0.004, 0, 0])
    return flange


def solve_ik(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    site: int,
    pos: np.ndarray,
    mat: np.ndarray,
    q0: np.ndarray,
    *,
    tol: float = 1e-12,
    max_iter: int = 100,
    damping: float = 1e-8,
) -> np.ndarray:
    """Joint angles (6,) that put ``site`` at ``pos`` [m] with orientation ``mat`` (3x3).

    Damped least squares on the site Jacobian of the first 6 dofs, started at ``q0``;
    ``data.qpos[:6]`` is overwritten (scratch). Raises :class:`ConfigError` if the pose is
    out of reach (squared pose error above ``tol`` in m² + rad² after ``max_iter``).
    """
    from assemblykit.sim.iiwa import solve_ik as dls_ik

    return dls_ik(
        model, data, site, pos, mat, q0, tol=tol, max_iter=max_iter, damping=damping,
        nullspace_gain=0.0, n_joints=N_JOINTS, arm="UR5e-like arm",
    )  # fmt: skip

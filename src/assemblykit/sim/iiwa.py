"""A KUKA LBR iiwa 14 R820-like 7-DoF arm built in code with :class:`mujoco.MjSpec`.

Nothing is downloaded: the arm is assembled from published figures.

Kinematics (KUKA LBR iiwa 14 R820 data sheet; the DH distances of the "SRS" arm
d1 = 0.36, d3 = 0.42, d5 = 0.40, d7 = 0.126 m). At zero joint angles the arm stands straight
up and every link frame is parallel to the world frame; joints 1, 3, 5, 7 turn about the link
z axis, joints 2, 4, 6 about the link y axis. The joint origins sit where the ROS-Industrial
``lbr_iiwa_14_r820`` description puts them (0.1575, 0.2025, 0.2045, 0.2155, 0.1845, 0.2155,
0.081 m, flange 0.045 m beyond joint 7), which adds up to the DH distances above.

Joint limits (data sheet): ±170, ±120, ±170, ±120, ±170, ±120, ±175 deg. Rated torques
(data sheet, iiwa 14): 320, 320, 176, 176, 110, 40, 40 N·m; they clamp the actuators and the
gravity compensation together (``actfrcrange``), as the drive limits do on the real arm.

Link masses and inertias are **approximate**: the masses (4, 4, 3, 2.7, 1.7, 1.8, 0.3 kg)
follow the ``iiwa_stack`` URDF of the iiwa 14 (itself an estimate, not KUKA's identified
values); centres of mass are placed along each link where that description puts them, and
the inertia tensors are those of solid cylinders of the link's mass and size (diagonal in
the link frame). The reflected rotor inertias (``armature``) are plausible values for
harmonic drives of ratio ~100–160, not measured ones. Treat the dynamics as "iiwa-like":
the right size and reach, not an identified model.

Control, as the iiwa's own modes:

- *joint impedance* (:func:`add_iiwa14`): every joint has a position servo
  ``tau = kp (q_ref - q) - kd qdot`` plus gravity compensation computed by the simulator
  from the model (``actuatorgravcomp``), both clamped together by the rated torque.
  Cartesian targets become ``q_ref`` by damped-least-squares inverse kinematics through the
  model's own site Jacobian (:func:`solve_ik`, :func:`joint_path`).
- *Cartesian impedance* (:func:`add_cartesian_impedance`): a spring-damper between the TCP
  and a reference frame, ``tau = J^T (K (x_ref - x) - D xdot)`` with the TCP's Jacobian
  ``J``, computed each step by MuJoCo's site transmission (its moment arms are ``J``), so
  the damping is integrated implicitly and a 1 ms step stays stable at stiff settings.
  Weak joint servos then only hold the elbow (the null space of the 7-DoF arm).

The total commanded joint torque is what the link-side torque sensors measure
(``jointactuatorfrc`` sensors ``tau1..7``).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from assemblykit.errors import ConfigError

__all__ = [
    "IIWA14",
    "ArmGains",
    "add_cartesian_impedance",
    "add_iiwa14",
    "build_arm_spec",
    "joint_path",
    "rotation_error",
    "solve_ik",
]

N_JOINTS = 7

# Link geometry and inertial data (see the module docstring for sources).
IIWA14: dict[str, tuple] = {
    # offset of joint i's frame from joint i-1's frame (m); joint 1 from the base
    "joint_pos": (
        (0.0, 0.0, 0.1575),
        (0.0, 0.0, 0.2025),
        (0.0, 0.0, 0.2045),
        (0.0, 0.0, 0.2155),
        (0.0, 0.0, 0.1845),
        (0.0, 0.0, 0.2155),
        (0.0, 0.0, 0.081),
    ),
    "joint_axis": (
        (0, 0, 1),
        (0, 1, 0),
        (0, 0, 1),
        (0, -1, 0),
        (0, 0, 1),
        (0, 1, 0),
        (0, 0, 1),
    ),
    "flange_z": (0.045,),
    "mass": (4.0, 4.0, 3.0, 2.7, 1.7, 1.8, 0.3),
    # centre of mass in the link frame (m)
    "com": (
        (0.0, -0.03, 0.12),
        (0.0003, 0.042, 0.059),
        (0.0, 0.03, 0.13),
        (0.0, 0.034, 0.067),
        (0.0001, 0.021, 0.076),
        (0.0, 0.0004, 0.0006),
        (0.0, 0.0, 0.02),
    ),
    # (radius, length) of the solid cylinder whose inertia stands for the link's (m)
    "cylinder": (
        (0.075, 0.30),
        (0.075, 0.30),
        (0.070, 0.30),
        (0.065, 0.28),
        (0.060, 0.27),
        (0.055, 0.15),
        (0.045, 0.06),
    ),
    "range_deg": (170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 175.0),
    "torque_limit": (320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0),
    "velocity_limit_deg": (85.0, 85.0, 100.0, 75.0, 130.0, 135.0, 135.0),
    "armature": (0.4, 0.4, 0.2, 0.2, 0.1, 0.05, 0.05),
    "damping": (0.5, 0.5, 0.3, 0.3, 0.2, 0.1, 0.1),
}


@dataclass(frozen=True)
class ArmGains:
    """Joint impedance of the arm.

    Parameters
    ----------
    kp : tuple of 7 float
        Joint stiffness [N·m/rad].
    kd : tuple of 7 float
        Joint damping [N·m·s/rad].
    """

    kp: tuple[float, ...] = (20000.0, 20000.0, 10000.0, 10000.0, 5000.0, 3000.0, 2000.0)
    kd: tuple[float, ...] = (200.0, 200.0, 100.0, 100.0, 40.0, 20.0, 12.0)

    def __post_init__(self) -> None:
        for name in ("kp", "kd"):
            v = tuple(float(x) for x in getattr(self, name))
            if len(v) != N_JOINTS or min(v) < 0:
                raise ConfigError(f"ArmGains.{name} must be {N_JOINTS} values >= 0, got {v}")
            object.__setattr__(self, name, v)


def _cylinder_inertia(mass: float, radius: float, length: float) -> list[float]:
    ixx = mass * (3 * radius**2 + length**2) / 12.0
    return [ixx, ixx, 0.5 * mass * radius**2]


def add_iiwa14(
    spec: mujoco.MjSpec,
    *,
    base_pos: tuple[float, float, float] = (0.0, 0.0, 0.0),
    gains: ArmGains | None = None,
    prefix: str = "",
) -> mujoco.MjsBody:
    """Add the arm (base, 7 links, flange) with servos and torque sensors to ``spec``.

    Parameters
    ----------
    spec : mujoco.MjSpec
        Scene to add to.
    base_pos : tuple of float
        Base position in the world [m].
    gains : ArmGains, optional
        Joint impedance (default :class:`ArmGains`).
    prefix : str
        Prefix of every element name.

    Returns
    -------
    mujoco.MjsBody
        The flange body (link 7), to which a tool is attached; its frame origin is the
        flange centre, z along the flange normal.

    Notes
    -----
    Elements are named ``{prefix}joint{i}``, ``{prefix}servo{i}`` (position actuators, ctrl is
    ``q_ref`` in rad) and ``{prefix}tau{i}`` (``jointactuatorfrc`` sensors: servo torque plus
    gravity compensation, i.e. the measured joint torque), i = 1..7. Arm geoms are visual
    only (``contype = conaffinity = 0``).
    """
    g = gains or ArmGains()
    d = IIWA14
    base = spec.worldbody.add_body(name=f"{prefix}base", pos=list(base_pos))
    base.add_geom(
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[0.09, 0.08, 0],
        pos=[0, 0, 0.08],
        rgba=[0.4, 0.4, 0.4, 1],
        contype=0,
        conaffinity=0,
        mass=5.0,
    )
    parent = base
    for i in range(N_JOINTS):
        mass = d["mass"][i]
        radius, length = d["cylinder"][i]
        link = parent.add_body(
            name=f"{prefix}link{i + 1}",
            pos=list(d["joint_pos"][i]),
            mass=mass,
            ipos=list(d["com"][i]),
            inertia=_cylinder_inertia(mass, radius, length),
            explicitinertial=True,
            gravcomp=1.0,
        )
        # MjSpec reads angles in degrees unless the compiler is told otherwise
        lim = d["range_deg"][i] if spec.compiler.degree else np.deg2rad(d["range_deg"][i])
        link.add_joint(
            name=f"{prefix}joint{i + 1}",
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=list(d["joint_axis"][i]),
            range=[-lim, lim],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            armature=d["armature"][i],
            damping=d["damping"][i],
            actgravcomp=True,
            actfrclimited=mujoco.mjtLimited.mjLIMITED_TRUE,
            actfrcrange=[-d["torque_limit"][i], d["torque_limit"][i]],
        )
        seg = d["joint_pos"][i + 1][2] if i + 1 < N_JOINTS else d["flange_z"][0]
        link.add_geom(
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            fromto=[0, 0, 0, 0, 0, seg],
            size=[0.8 * radius, 0, 0],
            rgba=[0.9, 0.5, 0.1, 1] if i % 2 else [0.85, 0.85, 0.85, 1],
            contype=0,
            conaffinity=0,
            mass=0,
        )
        parent = link
    flange = parent
    flange.add_site(name=f"{prefix}flange", pos=[0, 0, d["flange_z"][0]])
    for i in range(N_JOINTS):
        act = spec.add_actuator(
            name=f"{prefix}servo{i + 1}",
            target=f"{prefix}joint{i + 1}",
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
        )
        act.set_to_position(kp=g.kp[i], kv=g.kd[i])
        # the drive limit is on the joint (actfrcrange), shared with gravity compensation
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
        spec.add_sensor(
            name=f"{prefix}tau{i + 1}",
            type=mujoco.mjtSensor.mjSENS_JOINTACTFRC,
            objtype=mujoco.mjtObj.mjOBJ_JOINT,
            objname=f"{prefix}joint{i + 1}",
        )
    return flange


CART_AXES = ("x", "y", "z", "rx", "ry", "rz")


def add_cartesian_impedance(
    spec: mujoco.MjSpec,
    *,
    site: str,
    refsite: str,
    stiffness: tuple[float, ...],
    damping: tuple[float, ...],
    prefix: str = "",
) -> list[str]:
    """Add a 6-axis Cartesian spring-damper from ``site`` to ``refsite``.

    Parameters
    ----------
    spec : mujoco.MjSpec
    site, refsite : str
        The TCP site and the (fixed or mocap) reference site whose frame the command is in.
    stiffness : tuple of 6 float
        ``(kx, ky, kz)`` [N/m] and ``(krx, kry, krz)`` [N·m/rad].
    damping : tuple of 6 float
        [N·s/m] and [N·m·s/rad].
    prefix : str
        Prefix of the actuator names ``cart_x, cart_y, cart_z, cart_rx, cart_ry, cart_rz``.

    Returns
    -------
    list of str
        Actuator names; their ``ctrl`` is the commanded displacement of ``site`` in the
        ``refsite`` frame (m; rad as a rotation vector, valid for small rotations).
    """
    if len(stiffness) != 6 or len(damping) != 6:
        raise ConfigError("add_cartesian_impedance: stiffness and damping need 6 values each")
    names = []
    for k, axis in enumerate(CART_AXES):
        gear = [0.0] * 6
        gear[k] = 1.0
        name = f"{prefix}cart_{axis}"
        act = spec.add_actuator(
            name=name, trntype=mujoco.mjtTrn.mjTRN_SITE, target=site, refsite=refsite, gear=gear
        )
        act.set_to_position(kp=float(stiffness[k]), kv=float(damping[k]))
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
        names.append(name)
    return names


def build_arm_spec(*, timestep: float = 0.001, gains: ArmGains | None = None) -> mujoco.MjSpec:
    """A scene with the arm only (gravity, implicit-fast integration, ``timestep`` s)."""
    spec = mujoco.MjSpec()
    spec.modelname = "iiwa14"
    spec.option.timestep = timestep
    # implicit in the servo damping: stiff joint servos stay stable at a 1 ms step
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    add_iiwa14(spec, gains=gains)
    return spec


def rotation_error(target: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Rotation vector (world frame) that turns ``current`` into ``target`` (3x3 matrices)."""
    r = target @ current.T
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(r).ravel())
    vel = np.empty(3)
    mujoco.mju_quat2Vel(vel, quat, 1.0)
    return vel


def solve_ik(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    site: int,
    pos: np.ndarray,
    mat: np.ndarray,
    q0: np.ndarray,
    *,
    q_rest: np.ndarray | None = None,
    tol: float = 1e-9,
    max_iter: int = 200,
    damping: float = 1e-6,
    nullspace_gain: float = 0.1,
    n_joints: int = N_JOINTS,
    arm: str = "arm",
) -> np.ndarray:
    """Joint angles that put ``site`` at ``pos`` with orientation ``mat``.

    Damped least squares on the site Jacobian of the model (first ``n_joints`` dofs: 7 for
    this arm, 6 for the UR5e-like one of :mod:`assemblykit.sim._ur5e`), with a null-space
    pull towards ``q_rest`` that selects one arm posture out of the redundant family (so
    neighbouring targets get neighbouring solutions).

    Parameters
    ----------
    model, data : mujoco.MjModel, mujoco.MjData
        ``data`` is scratch space: its ``qpos`` is overwritten.
    site : int
        Site id.
    pos : array of shape (3,)
        Target position [m].
    mat : array of shape (3, 3)
        Target orientation.
    q0 : array of shape (7,)
        Start of the iteration [rad].
    q_rest : array of shape (7,), optional
        Posture preferred in the null space (default ``q0``).
    tol : float
        Stop when the squared pose error (m², rad²) is below ``tol``.

    Returns
    -------
    ndarray of shape (7,)

    Raises
    ------
    ConfigError
        If the target is not reached (out of reach or beyond the joint limits).
    """
    n = int(n_joints)
    q = np.array(q0, dtype=float)
    rest = q.copy() if q_rest is None else np.asarray(q_rest, dtype=float)
    lo, hi = model.jnt_range[:n, 0], model.jnt_range[:n, 1]
    jacp = np.zeros((3, model.nv))
    jacr = np.zeros((3, model.nv))
    err = np.inf
    for _ in range(max_iter):
        data.qpos[:n] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        e = np.concatenate(
            [pos - data.site_xpos[site], rotation_error(mat, data.site_xmat[site].reshape(3, 3))]
        )
        err = float(e @ e)
        if err < tol:
            return q
        mujoco.mj_jacSite(model, data, jacp, jacr, site)
        jac = np.vstack([jacp[:, :n], jacr[:, :n]])
        jjt = jac @ jac.T + damping * np.eye(6)
        jpinv = jac.T @ np.linalg.solve(jjt, np.eye(6))
        dq = jpinv @ e
        if nullspace_gain:
            dq = dq + (np.eye(n) - jpinv @ jac) @ (nullspace_gain * (rest - q))
        q = np.clip(q + dq, lo, hi)
    raise ConfigError(
        f"inverse kinematics did not reach position {np.round(pos, 4).tolist()} m "
        f"(squared pose error {err:.2e}); the target is out of reach of the {arm} or beyond "
        "its joint limits"
    )


def joint_path(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    site: int,
    positions: np.ndarray,
    mat: np.ndarray,
    q0: np.ndarray,
) -> np.ndarray:
    """Inverse kinematics along a sequence of positions (K, 3) with one orientation.

    Each solution starts from the previous one and is pulled to the posture of the first,
    so the path is continuous; returns joint angles of shape (K, 7).
    """
    out = np.empty((len(positions), N_JOINTS))
    q = solve_ik(model, data, site, positions[0], mat, q0)
    rest = q.copy()
    for k, p in enumerate(positions):
        q = solve_ik(model, data, site, p, mat, q, q_rest=rest)
        out[k] = q
    return out

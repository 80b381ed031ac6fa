"""Forward kinematics from the URDF chain and damped-least-squares inverse kinematics.

Forward kinematics composes, joint by joint from ``base_link`` to ``tcp``,
``T_origin(xyz, rpy) @ Rot(axis, q)`` — the transform tf2 reports on the real arm (seed
004 §2.3.4). It is batched: ``q`` of shape ``(n, 6)`` gives ``(n, 4, 4)``.

Inverse kinematics is Levenberg-Marquardt / damped least squares on the geometric
Jacobian (Wampler 1986; Buss 2009): ``dq = J^T (J J^T + lambda^2 I)^-1 e`` with the 6-D
pose error ``e = [p_target - p; w * rotvec(R_target R^T)]``, joint limits enforced by
clipping each step. Cartesian tracking warm-starts each sample from the previous solution,
so a smooth path gives a smooth joint trajectory on one IK branch. The IK iteration runs
in a numba kernel (``cache=True``) over the same chain arrays (about 30 us per solve), since a
demonstration is solved at every one of its ~800 frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from assemblykit.errors import DataError
from assemblykit.teach.arm import ArmModel, UrdfJoint, matrix_rpy, rpy_matrix


def _axis_rotation(axis: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Rodrigues: rotations by angles ``q`` (n,) about the unit ``axis``; (n, 3, 3)."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    s, c = np.sin(q)[:, None, None], np.cos(q)[:, None, None]
    return np.eye(3) + s * K + (1 - c) * (K @ K)


def _as_batch(q: np.ndarray, n_joints: int) -> tuple[np.ndarray, bool]:
    q = np.asarray(q, dtype=float)
    single = q.ndim == 1
    q2 = q[None, :] if single else q
    if q2.ndim != 2 or q2.shape[1] != n_joints:
        raise DataError(
            f"joint angles must have shape ({n_joints},) or (n, {n_joints}), got {q.shape}"
        )
    return q2, single


def joint_frames(arm: ArmModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Base-frame transforms after each revolute joint and of the tcp.

    Returns
    -------
    frames : ndarray of shape (n, n_joints, 4, 4)
        Frame of each joint (its origin and axis, after its own rotation).
    tcp : ndarray of shape (n, 4, 4)
    """
    q2, _ = _as_batch(q, arm.n_joints)
    n = len(q2)
    T = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    frames = np.empty((n, arm.n_joints, 4, 4))
    k = 0
    for joint in arm.chain:
        T = T @ joint.origin
        if joint.type != "fixed":
            R = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
            R[:, :3, :3] = _axis_rotation(np.asarray(joint.axis), q2[:, k])
            T = T @ R
            frames[:, k] = T
            k += 1
    return frames, T


def forward_kinematics(arm: ArmModel, q: np.ndarray) -> np.ndarray:
    """tcp transform(s) in ``base_link``: (6,) -> (4, 4), (n, 6) -> (n, 4, 4)."""
    _, single = _as_batch(q, arm.n_joints)
    T = joint_frames(arm, q)[1]
    return T[0] if single else T


def tcp_pose(arm: ArmModel, q: np.ndarray) -> np.ndarray:
    """tcp pose ``(x, y, z, roll, pitch, yaw)`` in m and rad (tf2's getRPY convention)."""
    T = forward_kinematics(arm, q)
    return np.concatenate([T[..., :3, 3], matrix_rpy(T[..., :3, :3])], axis=-1)


def pose_matrix(pose: np.ndarray) -> np.ndarray:
    """``(..., 6)`` poses ``(x, y, z, roll, pitch, yaw)`` -> ``(..., 4, 4)`` transforms."""
    pose = np.asarray(pose, dtype=float)
    T = np.zeros(pose.shape[:-1] + (4, 4))
    T[..., :3, :3] = rpy_matrix(pose[..., 3:])
    T[..., :3, 3] = pose[..., :3]
    T[..., 3, 3] = 1.0
    return T


def jacobian(arm: ArmModel, q: np.ndarray) -> np.ndarray:
    """Geometric Jacobian ``(6, n_joints)`` of the tcp in the base frame: rows ``v; omega``."""
    frames, tcp = joint_frames(arm, np.asarray(q, dtype=float)[None, :])
    p_tcp = tcp[0, :3, 3]
    J = np.empty((6, arm.n_joints))
    for k, joint in enumerate(arm.joints):
        R = frames[0, k, :3, :3]
        z = R @ (np.asarray(joint.axis) / np.linalg.norm(joint.axis))
        J[:3, k] = np.cross(z, p_tcp - frames[0, k, :3, 3])
        J[3:, k] = z
    return J


def rotation_vector(R: np.ndarray) -> np.ndarray:
    """Axis-angle vector of a rotation matrix (the log map), stable near 0 and pi."""
    cos = np.clip((np.trace(R) - 1) / 2, -1.0, 1.0)
    angle = np.arccos(cos)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if angle < 1e-7:
        return 0.5 * w
    if np.pi - angle < 1e-4:
        # near pi the antisymmetric part vanishes: take the axis from R + I
        B = (R + np.eye(3)) / 2
        axis = B[np.argmax(np.diag(B))]
        axis = axis / np.linalg.norm(axis)
        return angle * axis
    return angle / (2 * np.sin(angle)) * w


@dataclass(frozen=True)
class IKResult:
    """Outcome of one :func:`solve_ik`."""

    q: np.ndarray
    position_error: float  # m
    rotation_error: float  # rad
    iterations: int
    converged: bool


def _chain_arrays(arm: ArmModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The chain as arrays for the compiled kernels: origins (m, 4, 4), unit axes (m, 3),
    movable flags (m,)."""
    cache = _CACHE.get(id(arm))
    if cache is None or cache[0] is not arm:
        origins = np.array([j.origin for j in arm.chain])
        axes = np.array([np.asarray(j.axis, float) / np.linalg.norm(j.axis) for j in arm.chain])
        movable = np.array([j.type != "fixed" for j in arm.chain])
        cache = (arm, origins, axes, movable)
        _CACHE[id(arm)] = cache
    return cache[1], cache[2], cache[3]


_CACHE: dict[int, tuple] = {}


@numba.njit(cache=True)
def _chain_nb(origins, axes, movable, q):  # pragma: no cover - compiled
    n_joints = 0
    for i in range(len(movable)):
        if movable[i]:
            n_joints += 1
    jpos = np.empty((n_joints, 3))
    jaxis = np.empty((n_joints, 3))
    T = np.eye(4)
    k = 0
    for i in range(len(movable)):
        T = T @ origins[i]
        if movable[i]:
            a = axes[i]
            jpos[k] = T[:3, 3]
            jaxis[k] = np.ascontiguousarray(T[:3, :3]) @ a
            c, s = np.cos(q[k]), np.sin(q[k])
            K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
            R = np.eye(4)
            R[:3, :3] = np.eye(3) + s * K + (1.0 - c) * (K @ K)
            T = T @ R
            k += 1
    return jpos, jaxis, T


@numba.njit(cache=True)
def _rotvec_nb(R):  # pragma: no cover - compiled
    cos = min(1.0, max(-1.0, (R[0, 0] + R[1, 1] + R[2, 2] - 1.0) / 2.0))
    angle = np.arccos(cos)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if angle < 1e-7:
        return 0.5 * w
    if np.pi - angle < 1e-4:
        best = 0
        for i in range(3):
            if R[i, i] > R[best, best]:
                best = i
        axis = (R[best] + np.eye(3)[best]) / 2.0
        return angle * axis / np.linalg.norm(axis)
    return angle / (2.0 * np.sin(angle)) * w


@numba.njit(cache=True)
def _ik_nb(origins, axes, movable, lower, upper, target, q0, weights, lam2, ptol, rtol,
           max_iter, max_step):  # pragma: no cover - compiled  # fmt: skip
    q = np.minimum(np.maximum(q0.copy(), lower), upper)
    perr = np.inf
    rerr = np.inf
    n = len(q)
    for it in range(max_iter + 1):
        jpos, jaxis, T = _chain_nb(origins, axes, movable, q)
        dp = target[:3, 3] - T[:3, 3]
        dr = _rotvec_nb(np.ascontiguousarray(target[:3, :3]) @ np.ascontiguousarray(T[:3, :3]).T)
        perr = np.sqrt((dp**2).sum())
        rerr = np.sqrt((dr**2).sum())
        if (perr < ptol and rerr < rtol) or it == max_iter:
            return q, perr, rerr, it
        J = np.empty((6, n))
        for k in range(n):
            J[:3, k] = np.cross(jaxis[k], T[:3, 3] - jpos[k]) * weights[:3]
            J[3:, k] = jaxis[k] * weights[3:]
        e = np.empty(6)
        e[:3] = dp * weights[:3]
        e[3:] = dr * weights[3:]
        dq = J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(6), e)
        big = np.abs(dq).max()
        if big > max_step:
            dq *= max_step / big
        q = np.minimum(np.maximum(q + dq, lower), upper)
    return q, perr, rerr, max_iter


def solve_ik(
    arm: ArmModel,
    target: np.ndarray,
    q0: np.ndarray,
    *,
    damping: float = 0.02,
    orientation_weight: float = 0.3,
    position_tol: float = 1e-6,
    rotation_tol: float = 1e-5,
    max_iter: int = 100,
    max_step: float = 0.3,
) -> IKResult:
    """Joint angles putting the tcp at ``target`` (4x4, or a 6-vector pose), from ``q0``.

    Parameters
    ----------
    arm : ArmModel
    target : ndarray of shape (4, 4) or (6,)
    q0 : ndarray of shape (n_joints,)
        Start (the previous sample's solution when tracking).
    damping : float, default=0.02
        ``lambda`` of damped least squares: larger is steadier near singularities, slower.
    orientation_weight : float, default=0.3
        Metres per radian weighting the rotation error against the position error.
    position_tol, rotation_tol : float
        Convergence: position error (m) and rotation error (rad) both below.
    max_iter : int, default=100
    max_step : float, default=0.3
        Largest joint change per iteration (rad), a trust region.
    """
    T_t = pose_matrix(target) if np.shape(target) == (6,) else np.asarray(target, dtype=float)
    if T_t.shape != (4, 4):
        raise DataError(
            f"target must be a 4x4 transform or a 6-vector pose, got {np.shape(target)}"
        )
    origins, axes, movable = _chain_arrays(arm)
    w = float(orientation_weight)
    q, perr, rerr, it = _ik_nb(
        origins, axes, movable, arm.lower, arm.upper, np.ascontiguousarray(T_t),
        np.asarray(q0, dtype=float), np.array([1.0, 1.0, 1.0, w, w, w]), float(damping) ** 2,
        float(position_tol), float(rotation_tol), int(max_iter), float(max_step),
    )  # fmt: skip
    return IKResult(
        q, float(perr), float(rerr), int(it), bool(perr < position_tol and rerr < rotation_tol)
    )


def track_poses(
    arm: ArmModel,
    targets: np.ndarray,
    q0: np.ndarray,
    *,
    max_iter: int = 30,
    **ik: float,
) -> tuple[np.ndarray, np.ndarray]:
    """IK along a path of poses, each warm-started from the previous solution.

    Parameters
    ----------
    targets : ndarray of shape (n, 4, 4) or (n, 6)
    q0 : ndarray of shape (n_joints,)

    Returns
    -------
    q : ndarray of shape (n, n_joints)
    position_error : ndarray of shape (n,)
        Residual tcp position error of each sample (m).
    """
    targets = np.asarray(targets, dtype=float)
    if targets.ndim == 2 and targets.shape[1] == 6:
        targets = pose_matrix(targets)
    out = np.empty((len(targets), arm.n_joints))
    err = np.empty(len(targets))
    q = np.asarray(q0, dtype=float)
    for i, T in enumerate(targets):
        res = solve_ik(arm, T, q, max_iter=max_iter, **ik)
        q = res.q
        out[i], err[i] = q, res.position_error
    return out, err


__all__ = [
    "IKResult",
    "UrdfJoint",
    "forward_kinematics",
    "jacobian",
    "joint_frames",
    "pose_matrix",
    "rotation_vector",
    "solve_ik",
    "tcp_pose",
    "track_poses",
]

"""The URDF arm: FK against MuJoCo's kinematics of the same file, Jacobian, DLS IK."""

import mujoco
import numpy as np
import pytest

from assemblykit.errors import FormatError
from assemblykit.teach.arm import AXIS_SEQUENCE, load_arm, matrix_rpy, rpy_matrix, urdf_text
from assemblykit.teach.kinematics import (
    forward_kinematics,
    jacobian,
    rotation_vector,
    solve_ik,
    tcp_pose,
    track_poses,
)

ARM = load_arm()


def test_urdf_chain_has_zxzxzx_axes_and_tcp():
    axes = "".join("XYZ"[int(np.argmax(np.abs(j.axis)))] for j in ARM.joints)
    assert axes == AXIS_SEQUENCE == "ZXZXZX"
    assert ARM.chain[-1].child == "tcp" and ARM.chain[-1].type == "fixed"
    assert (ARM.lower < 0).all() and (ARM.upper > 0).all()
    # zero configuration: the arm points straight up, tcp at the summed link lengths
    assert forward_kinematics(ARM, np.zeros(6))[:3, 3] == pytest.approx([0, 0, 0.71], abs=1e-12)


def test_fk_matches_mujoco_for_random_joint_vectors():
    model = mujoco.MjModel.from_xml_string(urdf_text())
    data = mujoco.MjData(model)
    tcp = model.body("tcp").id
    q = np.random.default_rng(0).uniform(ARM.lower, ARM.upper, size=(200, 6))
    T = forward_kinematics(ARM, q)
    for i in range(len(q)):
        data.qpos[:] = q[i]
        mujoco.mj_kinematics(model, data)
        assert np.abs(data.xpos[tcp] - T[i, :3, 3]).max() < 1e-6  # far below a micrometre
        assert np.abs(data.xmat[tcp].reshape(3, 3) - T[i, :3, :3]).max() < 1e-9


def test_rpy_round_trip_and_tf2_convention():
    rpy = np.random.default_rng(1).uniform([-3, -1.5, -3], [3, 1.5, 3], size=(50, 3))
    assert matrix_rpy(rpy_matrix(rpy)) == pytest.approx(rpy, abs=1e-9)
    # R = Rz(yaw) Ry(pitch) Rx(roll): a pure yaw turns x into y
    assert rpy_matrix(np.array([0, 0, np.pi / 2])) @ [1, 0, 0] == pytest.approx(
        [0, 1, 0], abs=1e-12
    )


def test_jacobian_matches_finite_differences():
    q = np.array([1.2, 0.4, -0.3, 1.1, 0.5, 0.7])
    J = jacobian(ARM, q)
    eps = 1e-6
    for k in range(6):
        dq = np.zeros(6)
        dq[k] = eps
        Tp, Tm = forward_kinematics(ARM, q + dq), forward_kinematics(ARM, q - dq)
        assert (Tp[:3, 3] - Tm[:3, 3]) / (2 * eps) == pytest.approx(J[:3, k], abs=1e-7)
        w = rotation_vector(Tp[:3, :3] @ Tm[:3, :3].T) / (2 * eps)
        assert w == pytest.approx(J[3:, k], abs=1e-6)


def test_ik_recovers_reachable_poses():
    rng = np.random.default_rng(2)
    q_true = np.array([1.57, 0.64, 0.0, 1.6, 0.0, 0.9]) + rng.uniform(-0.3, 0.3, size=(20, 6))
    for q in q_true:
        target = forward_kinematics(ARM, q)
        res = solve_ik(ARM, target, q + rng.uniform(-0.15, 0.15, 6))
        assert res.converged
        assert res.position_error < 1e-6
        assert tcp_pose(ARM, res.q)[:3] == pytest.approx(target[:3, 3], abs=1e-5)


def test_track_poses_follows_a_circle_on_one_branch():
    q0 = np.array([1.57, 0.64, 0.0, 1.6, 0.0, 0.9])
    T0 = forward_kinematics(ARM, q0)
    s = np.linspace(0, 2 * np.pi, 300)
    targets = np.repeat(T0[None], len(s), axis=0)
    targets[:, 0, 3] += 0.015 * np.cos(s)
    targets[:, 1, 3] += 0.015 * np.sin(s)
    q, err = track_poses(ARM, targets, q0)
    assert err.max() < 1e-5
    assert np.abs(np.diff(q, axis=0)).max() < 0.05  # smooth: no branch jumps


def test_bad_urdf_is_one_clear_error(tmp_path):
    p = tmp_path / "broken.urdf"
    p.write_text("<robot name='x'><link name='base_link'/></robot>")
    with pytest.raises(FormatError, match="no joint chain"):
        load_arm(p)
    p.write_text("<robot")
    with pytest.raises(FormatError, match="not valid XML"):
        load_arm(p)

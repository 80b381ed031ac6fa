"""The iiwa 14-like arm: kinematics, limits, gravity compensation, IK, Cartesian impedance."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from assemblykit.errors import ConfigError
from assemblykit.sim.iiwa import (
    IIWA14,
    ArmGains,
    add_cartesian_impedance,
    add_iiwa14,
    build_arm_spec,
    joint_path,
    solve_ik,
)

Q_TOOL_DOWN = np.array([0.0, 0.5, 0.0, -1.6, 0.0, 1.05, 0.0])


def _site(model, name):
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)


def test_flange_height_at_zero_angles_is_the_sum_of_the_dh_distances():
    model = build_arm_spec().compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    # d1 + d3 + d5 + d7 of the LBR iiwa 14 R820 = 0.36 + 0.42 + 0.40 + 0.126 m
    np.testing.assert_allclose(data.site_xpos[_site(model, "flange")], [0, 0, 1.306], atol=1e-12)


def test_joint_and_torque_limits_are_the_data_sheet_values():
    model = build_arm_spec().compile()
    np.testing.assert_allclose(
        np.rad2deg(model.jnt_range[:, 1]), [170, 120, 170, 120, 170, 120, 175], rtol=1e-12
    )
    np.testing.assert_allclose(model.jnt_actfrcrange[:, 1], [320, 320, 176, 176, 110, 40, 40])
    assert model.opt.timestep <= 0.001


def test_gravity_compensated_arm_holds_its_pose_and_sensors_read_the_gravity_torque():
    model = build_arm_spec().compile()
    data = mujoco.MjData(model)
    data.qpos[:] = Q_TOOL_DOWN
    data.ctrl[:] = Q_TOOL_DOWN
    for _ in range(500):
        mujoco.mj_step(model, data)
    np.testing.assert_allclose(data.qpos, Q_TOOL_DOWN, atol=1e-9)
    mujoco.mj_forward(model, data)
    # at rest the measured joint torque is the gravity load, which is not small
    np.testing.assert_allclose(data.sensordata, data.qfrc_bias, atol=1e-9)
    assert abs(data.sensordata[1]) > 10.0


def test_inverse_kinematics_reaches_the_target_and_the_path_is_continuous():
    model = build_arm_spec().compile()
    data = mujoco.MjData(model)
    site = _site(model, "flange")
    mat = np.diag([-1.0, 1.0, -1.0])  # flange pointing down
    target = np.array([0.55, 0.05, 0.40])
    q = solve_ik(model, data, site, target, mat, Q_TOOL_DOWN)
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    np.testing.assert_allclose(data.site_xpos[site], target, atol=1e-5)
    np.testing.assert_allclose(data.site_xmat[site].reshape(3, 3), mat, atol=1e-5)
    path = np.column_stack([np.full(11, 0.55), np.full(11, 0.05), np.linspace(0.40, 0.39, 11)])
    qs = joint_path(model, data, site, path, mat, q)
    assert np.abs(np.diff(qs, axis=0)).max() < 0.01  # 1 mm steps -> small joint steps
    with pytest.raises(ConfigError, match="out of reach"):
        solve_ik(model, data, site, np.array([2.0, 0.0, 0.4]), mat, Q_TOOL_DOWN, max_iter=50)


def test_cartesian_impedance_deflects_by_force_over_stiffness():
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    spec.option.timestep = 0.001
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    flange = add_iiwa14(spec, gains=ArmGains(kp=(5.0,) * 7, kd=(2.0,) * 7))
    flange.add_site(name="tcp", pos=[0, 0, 0.2])
    model0 = spec.compile()
    data0 = mujoco.MjData(model0)
    site = _site(model0, "tcp")
    mat = np.diag([-1.0, 1.0, -1.0])
    pos = np.array([0.55, 0.0, 0.25])
    q0 = solve_ik(model0, data0, site, pos, mat, Q_TOOL_DOWN)
    spec.worldbody.add_site(name="ref", pos=pos.tolist(), quat=[0, 0, 1, 0])
    k = 20000.0
    add_cartesian_impedance(
        spec,
        site="tcp",
        refsite="ref",
        stiffness=(k, k, k, 500, 500, 500),
        damping=(600, 600, 600, 5, 5, 5),
    )
    model = spec.compile()
    data = mujoco.MjData(model)
    data.qpos[:7] = q0
    data.ctrl[:7] = q0
    site = _site(model, "tcp")  # ids move when sites are added
    body = model.site_bodyid[site]
    force = np.array([0.0, 0.0, 30.0])
    for _ in range(1500):
        mujoco.mj_kinematics(model, data)
        # the force acts at the TCP: apply it there (xfrc_applied is about the body's CoM)
        arm = data.site_xpos[site] - data.xipos[body]
        data.xfrc_applied[body, :3] = force
        data.xfrc_applied[body, 3:] = np.cross(arm, force)
        mujoco.mj_step(model, data)
    mujoco.mj_forward(model, data)
    dz = data.site_xpos[site][2] - pos[2]
    # weak posture servos add a little stiffness in parallel: within 5 % of F / K
    assert dz == pytest.approx(30.0 / k, rel=0.05)
    assert abs(data.site_xpos[site][0] - pos[0]) < 0.05 * dz


def test_arm_gains_are_validated():
    with pytest.raises(ConfigError, match="kp"):
        ArmGains(kp=(1.0,) * 6)
    assert len(IIWA14["mass"]) == 7

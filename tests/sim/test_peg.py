"""Peg-in-hole protocol of seed 001: physical sanity of the twin and the dataset it writes."""

from __future__ import annotations

import tomllib

import mujoco
import numpy as np
import pytest
import tomli_w

from assemblykit.data import Dataset
from assemblykit.errors import ConfigError, SafetyError
from assemblykit.registry import SCENES
from assemblykit.sim.peg import (
    AREA_NAMES,
    EQ1_CHANNELS,
    TRACE_CHANNELS,
    PegConfig,
    _build_spec,
    error_area,
    peg_episode,
    simulate_peg,
    traces_path,
)

# Tiny protocol: start 0.3 mm above the plate, 1 mm/s, 200 ms hold; exact hole and grasp so
# the commanded offset is the true error.
TINY = dict(
    approach_height_mm=0.3,
    descent_speed_mm_s=1.0,
    hold_ms=200.0,
    settle_ms=100.0,
    hole_pos_std_mm=0.0,
    grasp_offset_std_mm=0.0,
)
OFFSETS = {
    "center": (0.0, 0.0),
    "chamfer": (0.4, -0.3),  # beyond the clearance, within the 0.5 mm chamfer: guided in
    "rim": (1.0, 0.0),  # beyond clearance (0.1 mm) + chamfer (0.5 mm): rests on the edge
    "+x": (4.0, 0.0),
    "-x": (-4.0, 0.0),
    "+y": (0.0, 4.0),
    "-y": (0.0, -4.0),
}


def _episode(cfg, offset, index=0):
    return peg_episode(
        {"config": cfg.to_dict(), "index": index, "position": 0, "offset_mm": list(offset)}
    )


def _ch(ds, name):
    return ds.X[0, TRACE_CHANNELS.index(name), : int(ds.lengths[0])]


@pytest.fixture(scope="module")
def runs():
    cfg = PegConfig(**TINY)
    return cfg, {k: _episode(cfg, off) for k, off in OFFSETS.items()}


def _phase(ds, k):
    return _ch(ds, "phase") == k


def test_peg_inserts_at_zero_offset_but_not_outside_clearance_and_chamfer(runs):
    cfg, r = runs
    depth = {k: -_ch(ds, "tcp_z").min() for k, ds in r.items()}
    # centre: the peg goes down to the hole's floor (3 mm) and presses there
    assert depth["center"] == pytest.approx(cfg.hole_depth_mm, abs=0.1)
    assert depth["chamfer"] == pytest.approx(cfg.hole_depth_mm, abs=0.1)
    # 1 mm off: stays on the plate (only the contact's compression, a few micrometres)
    assert depth["rim"] < 0.05
    for k in ("+x", "-x", "+y", "-y"):
        assert depth[k] < 0.05


def test_fz_reaches_the_target_and_stays_within_the_bound(runs):
    cfg, r = runs
    for ds in r.values():
        fz = _ch(ds, "Fz")
        hold = fz[_phase(ds, 2)]
        assert len(hold) == cfg.hold_samples
        # a peg pressed into the chamfer slips now and then (single 2 ms dips): the median
        # holds the target, the mean within a newton
        assert np.median(hold) == pytest.approx(cfg.force_target_n, abs=0.5)
        assert hold.mean() == pytest.approx(cfg.force_target_n, abs=1.0)
        assert fz.max() < 1.1 * cfg.force_target_n < cfg.max_force_n
        assert ds.meta["episodes"][0]["max_force_n"] < 1.1 * cfg.force_target_n


def test_force_bound_stops_an_episode():
    # a fast descent overshoots 30 N; a bound just above the target trips the safety stop
    cfg = PegConfig(**{**TINY, "descent_speed_mm_s": 80.0, "max_force_n": 35.0})
    with pytest.raises(SafetyError, match="max_force_n"):
        _episode(cfg, (8.0, 0.0))


def test_torque_about_the_perpendicular_axis_flips_with_the_side_of_the_offset(runs):
    _, r = runs

    def mean_hold(k, name):
        return _ch(r[k], name)[_phase(r[k], 2)].mean()

    # contact centroid on the plate side, away from the hole: M = r x F with F up
    assert mean_hold("+x", "My") < -0.02 < 0.02 < mean_hold("-x", "My")
    assert mean_hold("-y", "Mx") < -0.02 < 0.02 < mean_hold("+y", "Mx")


def test_tared_wrist_sensor_reads_zero_in_free_air(runs):
    _, r = runs
    for ds in r.values():
        free = (_phase(ds, 0) | _phase(ds, 1)) & (_ch(ds, "tcp_z") > 0.05)
        assert free.sum() > 50
        for name in ("Fx", "Fy", "Fz"):
            assert abs(_ch(ds, name)[free].mean()) < 0.1  # N; raw reads the ~9 N tool weight
        for name in ("Mx", "My", "Mz"):
            assert abs(_ch(ds, name)[free].mean()) < 0.005


def test_external_joint_torques_vanish_in_free_motion_and_equal_jt_f_in_contact():
    cfg = PegConfig(**{**TINY, "sensor_noise": False})
    ds = _episode(cfg, (8.0, 0.0))
    tau_ext = np.stack([_ch(ds, f"tau_ext{i}") for i in range(1, 8)], axis=1)
    free = _phase(ds, 0) | (_phase(ds, 1) & (_ch(ds, "tcp_z") > 0.05))
    assert np.abs(tau_ext[free]).max() < 0.05  # N·m
    hold = np.flatnonzero(_phase(ds, 2))
    k = hold[len(hold) // 2]
    # oracle: the contact wrench at the TCP mapped through the TCP Jacobian, tau = -J^T w
    model = _build_spec(cfg, None, with_plate=False).compile()
    data = mujoco.MjData(model)
    data.qpos[:7] = [_ch(ds, f"q{i}")[k] for i in range(1, 8)]
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "tcp")
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jacp, jacr, site)
    w = np.array([_ch(ds, n)[k] for n in ("Fx", "Fy", "Fz", "Mx", "My", "Mz")])
    expected = -(jacp.T @ w[:3] + jacr.T @ w[3:])[:7]
    np.testing.assert_allclose(tau_ext[k], expected, atol=0.05)
    assert np.abs(tau_ext[k]).max() > 5.0  # 30 N at ~0.5 m lever


def test_episode_is_reproducible_from_the_seed():
    cfg = PegConfig(**{**TINY, "hole_pos_std_mm": 0.2, "grasp_offset_std_mm": 0.2})
    a, b = _episode(cfg, (4.0, 4.0), 7), _episode(cfg, (4.0, 4.0), 7)
    np.testing.assert_array_equal(a.X, b.X)
    c = _episode(cfg, (4.0, 4.0), 8)
    assert not np.array_equal(a.targets, c.targets)  # a new draw of hole and grasp errors


def test_error_areas_are_eight_sectors_and_a_center():
    e = np.array([[4, 0], [4, 4], [0, 4], [-4, 4], [-4, 0], [-4, -4], [0, -4], [4, -4]])
    assert [AREA_NAMES[k] for k in error_area(e)] == list(AREA_NAMES[:8])
    assert AREA_NAMES[error_area([[1.0, -1.0]])[0]] == "center"
    assert AREA_NAMES[error_area([[12.0, 4.0]])[0]] == "E"  # 18.4 deg
    assert AREA_NAMES[error_area([[8.0, 4.0]])[0]] == "NE"  # 26.6 deg
    grid = PegConfig().grid()
    assert grid.shape == (121, 2) and np.abs(grid).max() == 20.0
    counts = np.bincount(error_area(grid), minlength=9)
    assert counts[8] == 1 and counts.sum() == 121
    # square grid: the four axis sectors hold 13 points each, the four diagonal ones 17
    np.testing.assert_array_equal(counts[:8], [13, 17] * 4)


def test_config_validates_and_round_trips_through_toml():
    with pytest.raises(ConfigError, match="timestep"):
        PegConfig(timestep=0.002)
    with pytest.raises(ConfigError, match="clearance_mm"):
        PegConfig(clearance_mm=-0.1)
    with pytest.raises(ConfigError, match="max_force_n"):
        PegConfig(max_force_n=20.0)
    with pytest.raises(ConfigError, match="unknown"):
        PegConfig.from_dict({"type": "peg", "holdms": 1})
    cfg = PegConfig.quick(positions_mm=((1.0, 2.0), (3.0, 4.0)), seed=3)
    back = PegConfig.from_dict(tomllib.loads(tomli_w.dumps(cfg.to_dict())))
    assert back == cfg
    assert PegConfig().clearance_mm <= 0.2 and PegConfig().timestep <= 0.001


def test_simulate_peg_writes_hold_windows_and_resumable_traces(tmp_path):
    assert "peg" in SCENES.list()
    cfg = PegConfig(**{**TINY, "positions_mm": ((0.0, 0.0), (8.0, -8.0), (-12.0, 0.0))})
    out = tmp_path / "peg.h5"
    ds = SCENES.create("peg", config=cfg, out=out, progress=False, verbose=False)
    assert ds.X.shape == (3, 20, cfg.hold_samples)
    assert ds.channel_names == EQ1_CHANNELS and ds.sample_rate == 500.0
    assert ds.target_units == ("mm", "mm")
    assert [AREA_NAMES[k] for k in ds.y] == ["center", "SE", "W"]
    np.testing.assert_allclose(ds.targets, [[0, 0], [8, -8], [-12, 0]], atol=1e-4)
    assert ds.meta["realtime_factor"] > 0
    loaded = Dataset.load(out)
    np.testing.assert_array_equal(loaded.X, ds.X)
    traces = Dataset.load(traces_path(out))
    assert traces.X.shape[:2] == (3, len(TRACE_CHANNELS))
    assert (traces.lengths <= traces.length).all()
    # a second call finds every episode done and simulates nothing
    again = simulate_peg(cfg, out, progress=False, verbose=False)
    assert again.meta["sim_seconds"] == 0.0
    np.testing.assert_array_equal(again.X, ds.X)


def test_cli_simulate_peg_writes_dataset_traces_config_and_figure(tmp_path):
    from typer.testing import CliRunner

    from assemblykit.sim._cli import app

    cfg = PegConfig(**{**TINY, "positions_mm": ((4.0, 0.0), (0.0, -8.0))})
    toml = tmp_path / "peg.toml"
    toml.write_text(tomli_w.dumps(cfg.to_dict()))
    out = tmp_path / "peg.h5"
    res = CliRunner().invoke(
        app, ["peg", "--out", str(out), "--config", str(toml), "--no-progress"]
    )
    assert res.exit_code == 0, res.output
    assert "simulated s per wall s" in res.output
    assert Dataset.load(out).X.shape == (2, 20, cfg.hold_samples)
    assert traces_path(out).exists() and out.with_suffix(".png").stat().st_size > 10_000
    bad = CliRunner().invoke(app, ["peg", "--out", str(out), "--config", str(toml), "--seed", "-1"])
    assert bad.exit_code != 0 and "seed" in bad.output

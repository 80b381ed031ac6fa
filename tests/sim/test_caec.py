"""The CAEC twin (seed 002): tactile compliant grasp, 6-DoF poses, mating, data collection."""

import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from assemblykit.data import Dataset
from assemblykit.errors import ConfigError
from assemblykit.registry import SCENES
from assemblykit.sim.caec import (
    CaecConfig,
    CaecScene,
    caec_draw,
    caec_episode,
    image_layout,
    plot_caec_samples,
    rotmat_deg,
    rotvec_deg,
    simulate_caec,
    stack_observation,
)
from assemblykit.sim.mpcc import ensure_offscreen_gl
from assemblykit.sim.tactile import taxel_channel_names

G = 9.81


@pytest.fixture(scope="module")
def scene():
    return CaecScene(CaecConfig())


def test_config_validates_and_round_trips():
    cfg = CaecConfig(n_episodes=3, grip_force_n=8.0)
    assert CaecConfig.from_dict(cfg.to_dict()) == cfg
    assert cfg.to_dict()["type"] == "caec" and cfg.connector == "seed002"
    assert CaecConfig().n_samples == 20_000  # the paper's data set
    assert CaecConfig.quick().n_samples < 50
    for bad in (
        {"grip_force_n": 4.0},  # seed 002: 5-10 N
        {"grip_force_n": 11.0},
        {"height": 64, "width": 32},  # the tactile image is square
        {"tactile_window": 0},
        {"taxel_impulse_prob": 1.5},
        {"pad_timeconst": 0.001},
        {"connector": "seed009"},
        {"masks": True},
    ):
        with pytest.raises(ConfigError):
            CaecConfig(**bad)
    with pytest.raises(ConfigError, match="unknown"):
        CaecConfig.from_dict({"grip": 5})
    e = SCENES.get("caec")
    assert e.tags["kind"] == "connector-visuo-tactile" and e.tags["seed"] == 2


def test_rotation_helpers_invert():
    v = np.array([1.2, -2.5, 0.7])
    np.testing.assert_allclose(rotvec_deg(rotmat_deg(v)), v, atol=1e-9)


def test_grip_at_rest_spreads_over_the_taxels_and_carries_the_weight(scene):
    try:
        _grip_at_rest(scene)
    finally:  # the scene is shared by the module's tests: leave it at the nominal grip
        scene.set_grip_force(5.0)
        scene.reset_grasp()


def _grip_at_rest(scene):
    for grip in (5.0, 10.0):
        scene.set_grip_force(grip)
        # at rest: under MuJoCo 4.1.0 the 10 N grasp still shifts its weight between the
        # pads 0.3 s after the reset (y shear -0.25 / -0.05 N); by 0.6 s it has settled
        scene.reset_grasp(settle_s=0.6)
        tx = scene.taxels()
        assert scene.grip_force() == pytest.approx(grip)
        normal = tx[..., 2]
        loaded = (normal > 0.05).reshape(2, -1).sum(axis=1)
        assert (loaded >= 12).all(), loaded
        np.testing.assert_allclose(normal.sum(axis=(1, 2)), grip, rtol=0.2)
        # friction-held: each pad carries half the female's weight as downward shear
        # (pad y points to the flange, so the reading is -m g / 2)
        w = scene.model.body_mass[scene._female] * G
        np.testing.assert_allclose(tx[..., 1].sum(axis=(1, 2)), -w / 2, rtol=0.25)
        # the squeeze leaves a small tangential preload along pad x (the fingers' closing
        # motion under friction), the same on both pads, relaxing as the grasp settles
        # (MuJoCo 4.1.0: 3.6 % of the grip after 0.3 s, 1.5 % after 1.2 s)
        x = tx[..., 0].sum(axis=(1, 2))
        assert np.abs(x).max() < 0.05 * grip and abs(x[0] - x[1]) < 0.01
    scene.set_grip_force(5.0)
    with pytest.raises(ConfigError):
        scene.set_grip_force(0.0)


def test_deviation_equals_an_applied_6dof_offset(scene):
    # measured: |error| <= 0.07 mm and 0.11 deg after 1 s (impedance settling + slip)
    scene.reset_grasp()
    pt, Rt = scene.target_pose()
    scene.teleport_pose(pt + np.array([0, 0, 4e-3]), Rt)
    np.testing.assert_allclose(scene.deviation(), [0, 0, 4, 0, 0, 0], atol=1e-4)
    for off in ([1.5, -1.0, 4.0, 2.5, -2.0, 1.5], [-2.0, 0.8, 3.0, -1.5, 2.8, -2.9]):
        off = np.asarray(off)
        scene.command_pose(*scene.tool_pose_for(pt + off[:3] * 1e-3, Rt @ rotmat_deg(off[3:])))
        scene.step(1.0)
        err = scene.deviation() - off
        assert np.abs(err[:3]).max() < 0.15 and np.abs(err[3:]).max() < 0.25, err


def test_in_grasp_rotation_shows_in_deviation_and_in_the_pressure_map(scene):
    scene.reset_grasp()
    pt, Rt = scene.target_pose()
    scene.teleport_pose(pt + np.array([0, 0, 4e-3]), Rt)
    scene.step(0.2)
    dev0, tx0 = scene.deviation(), scene.taxels()
    # 1 deg about the connector axis (female z = TCP -z): the TCP yaws by -1 deg
    scene.set_grasp_offset([0, 0, 0, 0, 0, 1.0])
    scene.step(0.3)
    dev = scene.deviation() - dev0
    assert dev[5] == pytest.approx(-1.0, abs=0.1) and np.abs(dev[:5]).max() < 0.1
    assert scene.grasp_offset()[5] == pytest.approx(1.0, abs=0.1)  # friction holds it
    # the flats turn about the axis: one end of each pad is pressed harder, and the two
    # pads (mirrored about the axis, x_L = -x_R) see the same column order
    grad = lambda t: t[:, :, 3, 2].sum(axis=1) - t[:, :, 0, 2].sum(axis=1)  # noqa: E731
    assert (np.sign(grad(scene.taxels()) - grad(tx0)) == np.sign(grad(scene.taxels())[0])).all()
    assert np.abs(grad(scene.taxels()) - grad(tx0)).min() > 0.3


def _descend(sc: CaecScene, offset_mm, depth_mm=3.0):
    sc.reset_grasp()
    pt, Rt = sc.target_pose()
    top = pt + np.array([offset_mm[0], offset_mm[1], 3.5]) * 1e-3
    sc.teleport_pose(top, Rt)
    p0, R0 = sc.commanded_pose()
    free = sc.taxels()
    for k in range(50):  # 3.5 mm to the target + depth_mm in 0.75 s, then hold
        sc.command_pose(p0 - np.array([0, 0, (3.5 + depth_mm) * 1e-3 * (k + 1) / 50]), R0)
        sc.step(0.015)
    sc.step(0.3)
    return free, sc.taxels()


@pytest.mark.parametrize("offset", [0.0, 0.6])
def test_probes_mate_when_aligned_or_within_the_lead_in(scene, offset):
    _descend(scene, (offset, 0.0))
    assert scene.mated() and scene.insertion_depth_mm() > 3.0
    if offset:
        # the lead-ins push the face toward the male's axis (-x); the female slips in the
        # grasp, turning about +y around the grip centre 31.5 mm above the face (a face
        # shift of -theta * 31.5 mm), and deviation() shows it (TCP y = -female y)
        ry = scene.grasp_offset()[4]
        assert 0.4 < ry < 1.5, ry
        assert scene.deviation()[4] == pytest.approx(-ry, abs=0.1)


def test_probes_are_blocked_2mm_off_and_the_press_shows_as_shear(scene):
    free, tx = _descend(scene, (2.0, 0.0))
    assert not scene.mated() and abs(scene.insertion_depth_mm()) < 0.1
    fz = scene.contact_force()[2]
    assert 3.0 < fz < 8.0  # ~1500 N/m x 3.5 mm
    # the probes push the female toward the flange; the pads hold it by friction: each
    # reads +Fz/2 more shear along its y (toward the flange), the grip stays the grip
    d_shear = tx[..., 1].sum(axis=(1, 2)) - free[..., 1].sum(axis=(1, 2))
    np.testing.assert_allclose(d_shear, fz / 2, rtol=0.2)
    np.testing.assert_allclose(tx[..., 2].sum(axis=(1, 2)), 5.0, rtol=0.2)


def test_off_axis_press_tilts_the_female_toward_the_pads_as_physics_predicts(scene):
    # Female +y of the male: the probes push up on the -y side of its face, a torque about
    # -x; the top of the female turns toward +y (finger L, world +y): L's top rows are
    # pressed harder than its bottom rows, R's less; mirrored for -y.
    def top_minus_bottom(t):
        return t[:, :2, :, 2].sum(axis=(1, 2)) - t[:, 2:, :, 2].sum(axis=(1, 2))

    _, plus = _descend(scene, (0.0, 2.0))
    assert not scene.mated()
    _, minus = _descend(scene, (0.0, -2.0))
    gp, gm = top_minus_bottom(plus), top_minus_bottom(minus)
    assert gp[0] > 0.15 and gp[1] < -0.15, gp
    assert gm[0] < -0.15 and gm[1] > 0.15, gm


def _tiny(**kw):
    base = dict(n_episodes=2, samples_per_episode=3, height=32, width=32, tactile_window=8)
    base.update(kw)
    return CaecConfig(**base)


def _episode_in_fresh_process(cfg_dict, i):
    ds = caec_episode({"config": cfg_dict, "index": i})
    return ds.images, ds.X, ds.targets


def test_dataset_layout_resume_and_determinism(tmp_path):
    cfg = _tiny()
    out = tmp_path / "caec.h5"
    part = simulate_caec(cfg, out, limit=1, progress=False)
    assert len(part) == 3
    ds = simulate_caec(cfg, out, progress=False)  # resumes: episode 1 only
    assert ds.meta["frames_rendered"] == 2 * 4
    ds = Dataset.load(out)
    assert ds.images.shape == (6, 18, 32, 32) and ds.images.dtype == np.uint8
    assert ds.meta["image_layout"] == image_layout()
    assert image_layout()[6] == "cur/cam_x/R" and image_layout()[-1] == "cur/tactile/B"
    assert ds.X.shape == (6, 192, 8) and ds.X.dtype == np.float32 and ds.sample_rate == 125
    names = taxel_channel_names()
    assert ds.channel_names[:96] == tuple("ref/" + n for n in names)
    assert ds.channel_names[96:] == tuple("cur/" + n for n in names)
    assert ds.target_names == ("dx", "dy", "dz", "rx", "ry", "rz")
    assert ds.target_units == ("mm", "mm", "mm", "deg", "deg", "deg")
    assert ds.meta["caec"] == cfg.to_dict() and "target_scale" not in ds.meta
    np.testing.assert_array_equal(ds.groups, [0, 0, 0, 1, 1, 1])
    for g in range(2):
        s = ds.groups == g
        # one reference per episode, shared by its samples
        assert (ds.images[s, :6] == ds.images[s][0, :6]).all()
        assert (ds.X[s, :96] == ds.X[s][0, :96]).all()
        # the servo-like sequence converges: the last deviation is below the first
        first, last = ds.targets[s][0], ds.targets[s][-1]
        assert np.linalg.norm(last) < np.linalg.norm(first)
        # the first sample starts at the drawn disturbance (+ in-grasp kick, physics)
        d = caec_draw(cfg, g)
        np.testing.assert_allclose(first[3:], d.start_deg, atol=1.5)
    # grip normals sit near 5/16 N per taxel in the raw series (noise, rare impulses)
    z = ds.X[:, 2:96:3]
    assert 0.2 < np.median(z) < 0.45
    with pytest.raises(ConfigError, match="another config"):
        simulate_caec(_tiny(seed=1), out, progress=False)
    # an episode computed alone in a fresh process is what the file holds (resume-safe)
    ensure_offscreen_gl()
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(1, mp_context=ctx) as ex:
        images, X, targets = ex.submit(_episode_in_fresh_process, cfg.to_dict(), 1).result()
    np.testing.assert_array_equal(images, ds.images[3:])
    np.testing.assert_array_equal(X, ds.X[3:])
    np.testing.assert_array_equal(targets, ds.targets[3:])
    p = plot_caec_samples(ds, tmp_path / "fig.png")
    assert p.stat().st_size > 1000 and (tmp_path / "fig_tactile.png").stat().st_size > 1000


def test_stack_observation_orders_the_18_channels():
    ref = np.arange(9)[:, None, None] * np.ones((9, 4, 4), np.uint8)
    cur = ref + 100
    obs = stack_observation(ref, cur)
    assert obs.shape == (18, 4, 4)
    np.testing.assert_array_equal(
        obs[:, 0, 0], [*range(6), *range(100, 106), 6, 7, 8, 106, 107, 108]
    )
    with pytest.raises(ConfigError):
        stack_observation(ref[:6], cur[:6])


def test_cli_runs_a_tiny_config_and_writes_config_and_figures(tmp_path):
    from typer.testing import CliRunner

    from assemblykit.sim._cli import app

    toml = tmp_path / "c.toml"
    _tiny(n_episodes=1, samples_per_episode=2).to_toml(toml)
    out = tmp_path / "d.h5"
    res = CliRunner().invoke(
        app, ["caec", "--out", str(out), "--config", str(toml), "--no-progress"]
    )
    assert res.exit_code == 0, res.output
    assert len(Dataset.load(out)) == 2
    for p in (out.with_suffix(".config.toml"), out.with_suffix(".png")):
        assert p.exists()
    assert (tmp_path / "d_tactile.png").exists()
    bad = CliRunner().invoke(app, ["caec", "--out", str(out), "--seed", "-1"])
    assert bad.exit_code != 0

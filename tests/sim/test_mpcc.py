"""The MPCC twin (seed 003): geometry, mating physics, cameras, data collection, resume."""

import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import mujoco
import numpy as np
import pytest

from assemblykit.data import Dataset, train_val_test_split
from assemblykit.errors import ConfigError
from assemblykit.registry import SCENES
from assemblykit.sim.mpcc import (
    CONNECTORS,
    R_TCP,
    MpccConfig,
    MpccScene,
    deviation_offsets,
    ensure_offscreen_gl,
    offsets_mm,
    scale_offsets,
    simulate_mpcc,
    unscale_targets,
)

PARAMS = sorted(CONNECTORS)


def _spawned(fn, *args):
    """Run ``fn`` in a fresh process with offscreen GL (this process never renders)."""
    ensure_offscreen_gl()
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as ex:
        return ex.submit(fn, *args).result()


def test_config_validates_and_round_trips():
    cfg = MpccConfig(connector="seed002", n_episodes=3, masks=True)
    assert MpccConfig.from_dict(cfg.to_dict()) == cfg
    assert MpccConfig().n_samples == 12_000  # the paper's data set
    for bad in (
        {"connector": "seed009"},
        {"timestep": 0.005},
        {"max_offset_mm": 0},
        {"height": 8},
        {"cart_stiffness": [1, 2, 3]},
        {"masks": "yes"},
    ):
        with pytest.raises(ConfigError):
            MpccConfig(**bad)
    with pytest.raises(ConfigError, match="unknown"):
        MpccConfig.from_dict({"n_episode": 3})


def test_scene_is_registered():
    assert "mpcc" in [e.name if hasattr(e, "name") else e for e in SCENES.list()]


@pytest.mark.parametrize("connector", PARAMS)
def test_pins_have_the_papers_radial_clearance_in_the_holes(connector):
    p = CONNECTORS[connector]
    assert p.clearance_mm > 0
    sc = MpccScene(MpccConfig(connector=connector))
    m, d = sc.model, sc.data
    # pins 5 mm deep in the holes, exactly aligned (kinematic pose)
    sc.teleport_tcp(sc.aligned_tcp(hover_mm=-5.0))
    pins = [m.geom(f"pin{k}").id for k in range(3)]
    rings = [g for g in range(m.ngeom) if m.geom(g).name.startswith("hole")]
    fromto = np.zeros(6)
    gap = min(mujoco.mj_geomDistance(m, d, a, b, 0.01, fromto) for a in pins for b in rings)
    # the rings' inner faces are tangent to the hole circle: the gap is (D - d) / 2
    assert gap == pytest.approx(p.clearance_mm * 1e-3, abs=5e-6)


def _descend(connector: str, offset_mm: float) -> tuple[np.ndarray, np.ndarray]:
    sc = MpccScene(MpccConfig(connector=connector))
    start = sc.aligned_tcp() + np.array([offset_mm, 0.0, 0.0]) * 1e-3
    sc.teleport_tcp(start)
    for k in range(60):  # 9 mm down (3 mm hover + 6 mm) in 0.6 s, then hold
        sc.command_tcp(start + np.array([0.0, 0.0, -9e-3 * (k + 1) / 60]))
        sc.step(0.01)
    sc.step(0.3)
    return sc.offset_mm(), sc.contact_force()


@pytest.mark.parametrize("connector", PARAMS)
def test_pins_enter_when_aligned_and_are_blocked_1mm_off(connector):
    off, _ = _descend(connector, 0.0)
    assert off[2] < -5.5  # 6 mm commanded: the pins slid in
    off, force = _descend(connector, 1.0)
    assert off[2] > -0.1  # pin tips on the female's face
    assert force[2] > 20.0  # the impedance presses 4000 N/m x 6 mm = 24 N on it


def test_pins_within_the_lead_in_are_guided_in():
    # 0.6 mm off: inside clearance + chamfers (0.8 mm), the chamfers centre the female
    off, _ = _descend("seed003", 0.6)
    assert off[2] < -5.5 and abs(off[0]) <= 0.26


def test_teleport_reaches_the_pose_and_the_ring_turns():
    sc = MpccScene(MpccConfig())
    target = sc.aligned_tcp() + np.array([2.0, -1.0, 5.0]) * 1e-3
    sc.teleport_tcp(target)
    np.testing.assert_allclose(sc.tcp_position(), target, atol=1e-6)
    np.testing.assert_allclose(sc.tcp_rotation(), R_TCP, atol=1e-6)
    np.testing.assert_allclose(sc.offset_mm(), [2.0, -1.0, 8.0], atol=1e-3)
    sc.command_ring(0.5)
    sc.step(0.5)
    assert sc.ring_angle() == pytest.approx(0.5, abs=0.02)
    np.testing.assert_allclose(sc.tcp_position(), target, atol=2e-5)  # holds still


def test_randomisation_is_absolute_and_moves_the_reference_with_the_male():
    a = MpccScene(MpccConfig(), episode=3)
    b = MpccScene(MpccConfig())
    b.randomise(1)
    b.randomise(3)
    for name in ("light_dir", "light_diffuse", "mat_rgba", "body_pos", "cam_pos", "cam_quat"):
        np.testing.assert_array_equal(getattr(a.model, name), getattr(b.model, name))
    male = np.asarray(a.draw.male_offset_mm)
    assert np.abs(male).max() > 0
    np.testing.assert_allclose(
        (a.aligned_tcp() - MpccScene(MpccConfig()).aligned_tcp())[:2] * 1e3, male, atol=1e-9
    )


def test_deviation_targets_are_in_unit_range_and_invert_to_the_offsets():
    cfg = MpccConfig(n_episodes=50, samples_per_episode=20)
    d = deviation_offsets(cfg)
    assert d.shape == (1000, 2) and np.abs(d).max() <= 2.6
    assert np.abs(d).max() > 2.5  # the whole range is used
    t = scale_offsets(d, 2.6)
    assert t.min() >= 0 and t.max() <= 1
    np.testing.assert_allclose(scale_offsets([-2.6, 0.0, 2.6]), [0.0, 0.5, 1.0])
    np.testing.assert_allclose(unscale_targets(t, 2.6), d, atol=1e-12)
    np.testing.assert_array_equal(deviation_offsets(cfg, 7), d[140:160])


def _camera_checks(connector: str) -> dict:
    cfg = MpccConfig(connector=connector, height=96, width=96, pixel_noise=0.0)
    sc = MpccScene(cfg, episode=0)
    ref = sc.aligned_tcp()

    def centroids(masks):
        out = []
        for mk in masks:
            row = []
            for label in (1, 2):
                ys, xs = np.nonzero(mk == label)
                row.append((float(xs.mean()), float(ys.mean())) if len(xs) else (np.nan, np.nan))
            out.append(row)
        return np.array(out)  # (camera, label-1, (col, row))

    rgb0, m0 = sc.render_pair()
    sc.teleport_tcp(ref + np.array([2.6e-3, 0, 0]))
    _, mx = sc.render_pair()
    sc.teleport_tcp(ref + np.array([0, 2.6e-3, 0]))
    _, my = sc.render_pair()
    other = MpccScene(cfg, episode=1)
    rgb1, _ = other.render_pair(segmentation=False)
    return dict(
        counts=[np.bincount(mk.ravel(), minlength=3).tolist() for mk in m0],
        c0=centroids(m0),
        cx=centroids(mx),
        cy=centroids(my),
        shape=rgb0.shape,
        dtype=str(rgb0.dtype),
        episode_diff=float(np.abs(rgb0.astype(float) - rgb1).mean()),
    )


@pytest.mark.parametrize("connector", ["seed003"])
def test_cameras_see_the_connector_and_follow_the_tcp(connector):
    r = _spawned(_camera_checks, connector)
    assert r["shape"] == (2, 96, 96, 3) and r["dtype"] == "uint8"
    for counts in r["counts"]:  # both cameras see female (1) and male (2)
        assert counts[1] > 50 and counts[2] > 200
    # cameras ride on the end-effector: the held female stays put in the image...
    np.testing.assert_allclose(r["cx"][:, 0], r["c0"][:, 0], atol=0.5)
    # ...the fixed male moves against the TCP: cam_y (image right = +x) sees it go left
    # for +x, cam_x (image right = -y) sees it go right for +y (~1.6 px/mm at 96 px)
    assert r["cx"][1, 1, 0] - r["c0"][1, 1, 0] < -2.5
    assert abs(r["cx"][0, 1, 0] - r["c0"][0, 1, 0]) < 0.5  # along cam_x's optical axis
    assert r["cy"][0, 1, 0] - r["c0"][0, 1, 0] > 2.5
    assert abs(r["cy"][1, 1, 0] - r["c0"][1, 1, 0]) < 0.5
    assert r["episode_diff"] > 5  # lighting / colours vary between episodes


def test_dataset_round_trip_split_and_resume(tmp_path):
    cfg = MpccConfig(n_episodes=3, samples_per_episode=2, height=32, width=32, masks=True)
    out = tmp_path / "mpcc.h5"
    part = simulate_mpcc(cfg, out, limit=2, progress=False, verbose=False)
    assert len(part) == 4
    ds = simulate_mpcc(cfg, out, progress=False, verbose=False)  # resumes: episode 2 only
    assert ds.meta["frames_rendered"] == 4 * 3  # (ref + 2 dev) poses x 2 cams x (rgb + seg)
    ds = Dataset.load(out)
    assert ds.images.shape == (6, 16, 32, 32) and ds.images.dtype == np.uint8
    assert len(ds.meta["image_layout"]) == 16 and ds.meta["image_layout"][6] == "dev_cam_x_R"
    assert ds.X.shape == (6, 1, 1) and not ds.X.any() and ds.channel_names == ("none",)
    assert ds.target_names == ("dx", "dy")
    np.testing.assert_array_equal(ds.groups, [0, 0, 1, 1, 2, 2])
    assert ds.targets.min() >= 0 and ds.targets.max() <= 1
    np.testing.assert_allclose(offsets_mm(ds), deviation_offsets(cfg), atol=1e-5)
    # every sample of an episode carries the same reference pair
    np.testing.assert_array_equal(ds.images[0, :6], ds.images[1, :6])
    assert not np.array_equal(ds.images[0, 6:12], ds.images[1, 6:12])
    assert set(np.unique(ds.images[:, 12:])) == {0, 1, 2}
    # a fresh run gives the same file content as the chunked + resumed one
    fresh = simulate_mpcc(cfg, progress=False, verbose=False)
    np.testing.assert_array_equal(fresh.images, ds.images)
    tr, va, te = train_val_test_split(len(ds), (7, 2, 1), groups=ds.groups, random_state=0)
    assert len(tr) + len(va) + len(te) == 6
    assert not set(ds.groups[tr]) & (set(ds.groups[va]) | set(ds.groups[te]))
    with pytest.raises(ConfigError, match="another config"):
        simulate_mpcc(MpccConfig(n_episodes=4, samples_per_episode=2), out, progress=False)


def test_cli_quick_run_writes_dataset_config_and_figure(tmp_path):
    from typer.testing import CliRunner

    from assemblykit.sim._cli import app

    cfg_file = tmp_path / "tiny.toml"
    cfg_file.write_text("n_episodes = 2\nsamples_per_episode = 2\nheight = 32\nwidth = 32\n")
    out = tmp_path / "q.h5"
    res = CliRunner().invoke(
        app, ["mpcc", "--quick", "--config", str(cfg_file), "--out", str(out), "--no-progress"]
    )
    assert res.exit_code == 0, res.output
    assert len(Dataset.load(out)) == 4
    assert out.with_suffix(".png").exists() and out.with_suffix(".config.toml").exists()

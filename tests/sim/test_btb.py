import tomllib

import numpy as np
import pytest
import tomli_w

from assemblykit.data import Dataset
from assemblykit.errors import ConfigError
from assemblykit.ingest.dynpick import DYNPICK_SENSITIVITY, read_dynpick
from assemblykit.registry import SCENES
from assemblykit.sim.btb import (
    BtbConfig,
    collection_points,
    push_once,
    region_class,
    simulate_btb,
    write_dynpick_stream,
)

CFG = BtbConfig()
CHAMFER = slice(5, 27)  # series samples while the plug rides the lead-in and the walls


def test_config_round_trips_through_toml_and_rejects_bad_values():
    cfg = BtbConfig.quick(seed=3)
    d = tomllib.loads(tomli_w.dumps(cfg.to_dict()))
    assert BtbConfig.from_dict(d) == cfg
    with pytest.raises(ConfigError, match="unknown BtbConfig keys"):
        BtbConfig.from_dict({"grid_stepp_mm": 0.02})
    with pytest.raises(ConfigError, match="target_force_n"):
        BtbConfig(target_force_n=45.0)
    with pytest.raises(ConfigError, match="repetitions"):
        BtbConfig(repetitions=0)
    with pytest.raises(ConfigError, match="grid_step_mm"):
        BtbConfig(grid_step_mm=-0.02)


def test_grid_covers_the_tolerance_area_with_four_region_classes():
    pts = collection_points(CFG)
    grid = [p for p in pts if p["repetitions"] == CFG.repetitions]
    assert len(grid) == 9 * 11  # 0.02 mm over 0.18 x 0.23 mm centred on G
    dx = np.array([p["dx"] for p in grid])
    dy = np.array([p["dy"] for p in grid])
    assert np.abs(dx).max() <= 0.09 and np.abs(dy).max() <= 0.115
    np.testing.assert_array_equal(np.bincount(region_class(dx, dy, CFG)), [17, 26, 28, 28])
    assert region_class(0.0, 0.0, CFG) == 0
    out = [p for p in pts if p["repetitions"] == CFG.outside_repetitions]
    assert len(out) == 8
    assert (region_class([p["dx"] for p in out], [p["dy"] for p in out], CFG) == 4).all()


def test_aligned_push_mates_and_reaches_the_target_without_passing_the_limit():
    p = push_once(CFG, (0.0, 0.0), np.random.default_rng(0))
    assert p.stopped == "target" and p.mated
    assert CFG.target_force_n <= p.peak_force <= CFG.force_limit_n
    assert p.series[-1] >= CFG.target_force_n - 1.0
    # tared series starts at ~0: the sensor's random zero offset is gone
    assert abs(p.series[:3].mean()) < 1.0
    assert abs(p.tare_offset[2]) > 0


def test_push_outside_the_lead_in_jams_below_the_force_limit():
    p = push_once(CFG, (0.135, 0.0), np.random.default_rng(1))
    assert not p.mated
    assert p.peak_force <= CFG.force_limit_n
    assert p.true_wrench[:, 2].max() <= CFG.force_limit_n


def test_force_series_differ_between_centre_and_edge_regions():
    def chamfer_force(offset, seeds):
        return np.array(
            [push_once(CFG, offset, np.random.default_rng(s)).series[CHAMFER].mean() for s in seeds]
        )

    centre = chamfer_force((0.0, 0.0), range(3))  # class1
    edge = chamfer_force((0.08, 0.10), range(3, 6))  # class4
    assert region_class(0.08, 0.10, CFG) == 3
    # the lead-in pushes the film aside: ~k_film * offset more force while it slides
    pooled = np.sqrt((centre.var(ddof=1) + edge.var(ddof=1)) / 2) + 1e-3
    assert edge.mean() - centre.mean() > 0.4
    assert (edge.mean() - centre.mean()) / pooled > 3


def test_same_seed_same_push():
    a = push_once(CFG, (0.04, 0.02), np.random.default_rng(5))
    b = push_once(CFG, (0.04, 0.02), np.random.default_rng(5))
    np.testing.assert_array_equal(a.readings, b.readings)


def test_dynpick_stream_round_trips_through_ingest(tmp_path):
    push = write_dynpick_stream(CFG, tmp_path / "push.log", offset_mm=(0.06, 0.0), seed=2)
    rec = read_dynpick(tmp_path / "push.log")
    assert len(rec) == len(push.readings)
    assert (rec.n_corrupt, rec.n_dropped, rec.n_truncated) == (0, 0, 0)
    lsb = 1.0 / np.asarray(DYNPICK_SENSITIVITY)
    assert np.all(np.abs(rec.values - push.readings) <= lsb * 1e-6)
    # and the readings are the true wrench within the sensor's noise and zero offset
    err = push.readings - push.tare_offset - (push.true_wrench - push.true_wrench[:10].mean(0))
    assert np.abs(err[:, 2]).std() < 1.0


def test_simulate_btb_writes_a_labelled_dataset_and_is_registered(tmp_path):
    cfg = BtbConfig(grid_step_mm=0.09, repetitions=1, outside_repetitions=0)
    ds = simulate_btb(cfg, tmp_path / "btb.h5", progress=False)
    assert "btb" in SCENES.list()
    assert ds.X.shape == (9, 1, 50)
    assert ds.class_names == ("class1", "class2", "class3", "class4")
    assert ds.targets[:, 4].all()  # every in-tolerance push mated
    assert (ds.targets[:, 5] <= cfg.force_limit_n).all()
    np.testing.assert_array_equal(ds.groups, np.arange(9))
    again = Dataset.load(tmp_path / "btb.h5")
    np.testing.assert_array_equal(again.X, ds.X)
    assert again.meta["config"] == cfg.to_dict()
    with pytest.raises(ConfigError, match="different BtbConfig"):
        simulate_btb(
            BtbConfig(grid_step_mm=0.09, repetitions=1, outside_repetitions=0, seed=9),
            tmp_path / "btb.h5",
            progress=False,
        )


def test_cli_simulates_writes_config_and_one_figure_per_class(tmp_path):
    from typer.testing import CliRunner

    from assemblykit.cli import app

    cfg = tmp_path / "tiny.toml"
    cfg.write_text("grid_step_mm = 0.1\nrepetitions = 1\noutside_repetitions = 0\n")
    out = tmp_path / "btb.h5"
    args = [
        "simulate",
        "btb",
        "--out",
        str(out),
        "--config",
        str(cfg),
        "--seed",
        "4",
        "--no-progress",
    ]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    assert "simulated s per wall s" in res.output
    ds = Dataset.load(out)
    assert len(ds) == 3  # x = 0, y = -0.1, 0, 0.1 mm
    saved = BtbConfig.from_dict(tomllib.loads((tmp_path / "btb.config.toml").read_text()))
    assert saved.seed == 4 and saved.grid_step_mm == 0.1
    for c in np.unique(ds.y):
        assert (tmp_path / f"btb_{ds.class_names[c]}.png").stat().st_size > 1000
    bad = CliRunner().invoke(
        app,
        ["simulate", "btb", "--out", str(tmp_path / "b.h5"), "--config", str(cfg), "--seed", "-1"],
    )
    assert bad.exit_code != 0 and "seed must be >= 0" in bad.output


def test_push_once_is_the_stepped_twin_and_stays_bit_identical():
    """push_once = BtbTwin under the stop rule; the digests are the results of push_once
    before the twin was split out (same draws in the same order)."""
    import hashlib

    from assemblykit.sim.btb import BtbTwin

    for off, seed, digest, peak, mated in (
        ((0.04, 0.02), 5, "9c0c7028c92c48e9", 29.980206014398927, True),
        ((0.135, 0.0), 1, "615d1c3237c6744d", 29.930769753498982, False),
    ):
        p = push_once(CFG, off, np.random.default_rng(seed))
        h = hashlib.sha256(p.readings.tobytes() + p.series.tobytes()).hexdigest()[:16]
        assert (h, p.mated, p.stopped) == (digest, mated, "target")
        # the true (unquantised) force moves in the last bits between MuJoCo releases
        # (4.1.0: 29.98020601439904 for 29.980206014398927); the digitised readings do not
        assert p.peak_force == pytest.approx(peak, rel=1e-9)
    # the twin alone, never moved: only the sensor noise and gravity (plug ~2 g)
    twin = BtbTwin(CFG, (0.0, 0.0), np.random.default_rng(0), duration_s=0.01)
    for _ in range(10):
        twin.tick()
    assert twin.k == 10 and twin.ee_z > -1e-6 and not twin.seated()
    with pytest.raises(ConfigError, match="duration_s"):
        twin.tick()

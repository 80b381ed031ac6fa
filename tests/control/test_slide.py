"""The sliding-window collection: what search-and-insert's predictor sees while it slides."""

import numpy as np
import pytest

from assemblykit.control.slide import SlideConfig, simulate_peg_slide, slide_episode
from assemblykit.errors import ConfigError
from assemblykit.sim.peg import EQ1_CHANNELS, error_area

FZ = EQ1_CHANNELS.index("Fz")


def _episode(start, trial=0, **kw):
    cfg = SlideConfig.quick(trials=1, time_limit_s=2.0, **kw)
    params = {"config": cfg.to_dict(), "trial": trial, "episode": 7_000_000 + trial, "start_mm": start}  # fmt: skip
    return slide_episode(params)


def test_a_slide_records_pressed_windows_labelled_with_the_moving_true_error():
    ds = _episode([8.0, -6.0])
    assert ds.X.shape[1:] == (20, 10) and len(ds) > 20
    assert tuple(ds.channel_names) == EQ1_CHANNELS
    # every window is one search cycle under the held 30 N press (the search force loop)
    assert 20.0 < np.median(ds.X[:, FZ, -1]) < 36.0
    # the first label is the start error (plus the twin's hole and grasp draw, ~0.2 mm) ...
    assert np.abs(ds.targets[0] - [8.0, -6.0]).max() < 1.5
    # ... and the label follows the slide: the peg moves 0.1 mm a cycle toward the hole
    step = np.linalg.norm(np.diff(ds.targets, axis=0), axis=1)
    assert np.median(step) == pytest.approx(0.1, abs=0.04)
    assert np.linalg.norm(ds.targets[-1] - ds.targets[0]) > 1.0
    np.testing.assert_array_equal(ds.y, error_area(ds.targets))
    assert set(ds.groups) == {0}


def test_the_oracle_turns_the_slide_off_the_straight_line():
    straight = _episode([8.0, -6.0], max_turn_deg=0.0)
    turned = _episode([8.0, -6.0], max_turn_deg=108.0)
    n = min(len(straight), len(turned))
    d_straight = np.linalg.norm(straight.targets[:n], axis=1)
    d_turned = np.linalg.norm(turned.targets[:n], axis=1)
    # heading straight at the hole closes the distance faster than a turned heading
    assert d_straight[-1] < d_turned[-1] - 0.5
    # the straight slide's heading is the error's own direction (a line through the hole)
    e0, e1 = straight.targets[0], straight.targets[n - 1]
    cross = abs(e0[0] * e1[1] - e0[1] * e1[0]) / (np.linalg.norm(e0) * np.linalg.norm(e1))
    assert cross < 0.1


def test_a_start_inside_the_capture_range_records_no_window():
    ds = _episode([0.0, 0.0])  # the approach drops into the hole: no search cycle
    assert len(ds) == 0 and ds.X.shape == (0, 20, 10)


def test_the_file_equals_the_in_memory_collection_and_keeps_the_twin_config(tmp_path):
    cfg = SlideConfig.quick(trials=2, time_limit_s=1.5)
    on_disk = simulate_peg_slide(cfg, tmp_path / "slide.h5", progress=False)
    in_memory = simulate_peg_slide(cfg, None, progress=False)
    np.testing.assert_array_equal(on_disk.X, in_memory.X)
    np.testing.assert_array_equal(on_disk.targets, in_memory.targets)
    np.testing.assert_array_equal(on_disk.groups, in_memory.groups)
    assert sorted(set(on_disk.groups)) == [0, 1]
    # a model trained on it runs on the same twin (the predictor reads meta["config"])
    assert on_disk.meta["config"] == cfg.scene
    assert on_disk.meta["collection"] == cfg.to_dict()


@pytest.mark.parametrize(
    "bad",
    [
        {"trials": 0},
        {"window": 1.5},
        {"error_mm": float("nan")},
        {"max_turn_deg": 200.0},
        {"contact_force_n": 45.0},
        {"scene": {"hold_ms": -1.0}},
        {"scene": "peg"},
    ],
)
def test_bad_slide_configs_are_refused(bad):
    with pytest.raises(ConfigError):
        SlideConfig(**bad)


def test_slide_config_round_trips_and_refuses_unknown_fields():
    cfg = SlideConfig(trials=3, scene={"hold_ms": 300.0})
    assert SlideConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ConfigError, match="unknown key"):
        SlideConfig.from_dict({"trails": 3})
    with pytest.raises(ConfigError, match="type"):
        SlideConfig.from_dict({"type": "peg"})


def test_peg_windows_take_each_slide_window_once():
    from assemblykit.tasks.peg import peg_windows

    ds = _episode([8.0, -6.0])
    w = peg_windows(ds, inputs="tcp_ft", window=10, per_episode=10)
    assert len(w) == len(ds)  # the samples are the windows: no copies
    np.testing.assert_array_equal(w.X, ds.X[:, 14:20])
    np.testing.assert_array_equal(w.targets, ds.targets)

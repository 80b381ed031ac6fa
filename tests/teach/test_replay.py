"""Replay on the twin: joint playback and Cartesian IK tracking, without and with payload."""

import numpy as np
import pytest
from typer.testing import CliRunner

from assemblykit.teach._cli import app
from assemblykit.teach.demonstrations import simulate_demonstration, write_demo_csv
from assemblykit.teach.replay import build_twin_spec, replay


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    d = simulate_demonstration("rectangle", np.random.default_rng(4))
    return write_demo_csv(d.columns, tmp_path_factory.mktemp("replay") / "rectangle_000_raw.csv")


def test_joint_playback_is_accurate_without_payload_and_sags_with_one(demo):
    free = replay(demo, mode="joint")
    loaded = replay(demo, mode="joint", payload_kg=0.5)
    assert free.rmse_mm < 1.0
    assert loaded.rmse_mm > 1.0 and loaded.rmse_mm > 3 * free.rmse_mm
    assert loaded.iae > free.iae > 0
    # the unknown payload pulls the tool down: the error is mostly in z
    assert np.median(loaded.tcp[:, 2] - free.tcp[:, 2]) < -0.5e-3


def test_cartesian_tracking_works_off_the_payload_sag(demo):
    free = replay(demo, mode="cartesian")
    loaded = replay(demo, mode="cartesian", payload_kg=0.5)
    joint_loaded = replay(demo, mode="joint", payload_kg=0.5)
    assert free.rmse_mm < 1.0
    assert loaded.rmse_mm < 0.5 * joint_loaded.rmse_mm


def test_twin_has_servos_and_payload():
    m = build_twin_spec(payload_kg=0.5).compile()
    assert m.nu == 12 and m.body("payload").mass[0] == pytest.approx(0.5)


def test_cli_replay_json_reports_both_modes(demo):
    import json

    res = CliRunner().invoke(app, ["replay", str(demo), "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    for mode in ("joint", "cartesian"):
        for load in ("no_payload", "payload"):
            assert doc[mode][load]["rmse_mm"] > 0 and doc[mode][load]["iae"] > 0

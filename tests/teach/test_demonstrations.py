"""Teaching-mode recordings: the seed's CSV columns, trimming, FK consistency, reading back."""

import json

import numpy as np
import pytest

from assemblykit.errors import FormatError
from assemblykit.teach.arm import load_arm
from assemblykit.teach.demonstrations import (
    CSV_COLUMNS,
    JOINT_COLUMNS,
    TeachConfig,
    read_demo_csv,
    read_demonstrations,
    record_demonstrations,
    simulate_demonstration,
    template_path,
    write_demo_csv,
)
from assemblykit.teach.kinematics import tcp_pose
from assemblykit.teach.preprocess import trim_index


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    out = tmp_path_factory.mktemp("demos")
    record_demonstrations(TeachConfig(n_per_class=2, seed=5), out)
    return out


def test_recording_writes_raw_and_trimmed_csvs_with_the_seed_columns(demos):
    names = sorted(p.name for p in demos.iterdir())
    assert "demonstrations.json" in names
    assert "circle_000.csv" in names and "circle_000_raw.csv" in names
    assert len([n for n in names if n.endswith("_raw.csv")]) == 6
    header = (demos / "triangle_001.csv").read_text().splitlines()[0].split(",")
    assert header == CSV_COLUMNS
    assert header[:3] == ["timestamp", "frame", "joint1_rad"] and header[-6:] == [
        "x",
        "y",
        "z",
        "roll",
        "pitch",
        "yaw",
    ]


def test_trimmed_file_is_the_raw_file_from_ten_frames_before_z_below_020(demos):
    raw = read_demo_csv(demos / "rectangle_000_raw.csv")
    clean = read_demo_csv(demos / "rectangle_000.csv")
    start = trim_index(raw["z"])
    assert start > 0 and raw["z"][0] > 0.2  # the approach from above is in the raw file only
    assert len(clean["z"]) == len(raw["z"]) - start
    assert clean["timestamp"][0] == 0.0
    assert clean["frame"][0] == raw["frame"][start]
    assert (clean["z"][:10] >= 0.20).all() and clean["z"][10] < 0.20
    # 100 Hz, durations in the seed's 4.2-8.7 s range give or take the draw
    assert np.median(np.diff(clean["timestamp"])) == pytest.approx(0.01, abs=5e-4)
    assert 3.5 < clean["timestamp"][-1] < 10.0


def test_pose_columns_are_fk_of_the_recorded_joint_angles(demos):
    t = read_demo_csv(demos / "circle_001.csv")
    q = np.column_stack([t[c] for c in JOINT_COLUMNS["rad"]])
    pose = tcp_pose(load_arm(), q)
    assert pose[:, :3] == pytest.approx(np.column_stack([t["x"], t["y"], t["z"]]), abs=2e-6)
    assert np.column_stack([t[c] for c in JOINT_COLUMNS["deg"]]) == pytest.approx(
        np.rad2deg(q), abs=1e-3
    )
    rpm = np.column_stack([t[c] for c in JOINT_COLUMNS["rpm"]])
    expected = np.gradient(q, 0.01, axis=0) * 60 / (2 * np.pi)
    assert rpm[1:-1] == pytest.approx(expected[1:-1], abs=0.05)  # the raw file holds the edges
    # brake currents oppose motion on joints 3-6: current correlates negatively with speed
    cur = np.column_stack([t[c] for c in JOINT_COLUMNS["current"]])
    grav_free = cur[:, 5] - np.median(cur[:, 5])
    assert np.corrcoef(grav_free, rpm[:, 5])[0, 1] < 0


def test_the_traced_shape_is_the_template(demos):
    for name, corners in (("circle", 0), ("triangle", 3), ("rectangle", 4)):
        t = read_demo_csv(demos / f"{name}_000.csv")
        on = t["z"] < 0.105
        xy = np.column_stack([t["x"][on], t["y"][on]]) * 1e3
        # least-squares circle fit (Kasa): x^2 + y^2 = 2 a x + 2 b y + c
        A = np.column_stack([2 * xy, np.ones(len(xy))])
        a, b, c = np.linalg.lstsq(A, (xy**2).sum(axis=1), rcond=None)[0]
        r = np.linalg.norm(xy - [a, b], axis=1)
        # a circle keeps its radius (15 mm), polygons swing between corners and edges
        if corners == 0:
            assert r.std() < 1.0 and abs(np.median(r) - 15) < 1.5
        else:
            assert r.max() - r.min() > 5


def test_csv_round_trip(tmp_path):
    demo = simulate_demonstration("triangle", np.random.default_rng(0))
    p = write_demo_csv(demo.columns, tmp_path / "triangle_000_raw.csv")
    back = read_demo_csv(p)
    assert list(back) == CSV_COLUMNS
    for c in CSV_COLUMNS:
        assert back[c] == pytest.approx(demo.columns[c], rel=1e-6, abs=1e-9), c


def test_recording_is_reproducible_per_demonstration(tmp_path, demos):
    record_demonstrations(TeachConfig(n_per_class=1, seed=5, patterns=["circle"]), tmp_path)
    assert (tmp_path / "circle_000.csv").read_bytes() == (demos / "circle_000.csv").read_bytes()
    manifest = json.loads((demos / "demonstrations.json").read_text())
    assert manifest["config"]["n_per_class"] == 2 and len(manifest["demonstrations"]) == 6


def test_read_demonstrations_gives_pose_series_grouped_by_demonstration(demos):
    ds = read_demonstrations(demos)
    assert ds.X.shape == (6, 6, 500)
    assert ds.class_names == ("rectangle", "triangle", "circle")
    assert ds.channel_names == ("x", "y", "z", "roll", "pitch", "yaw")
    assert sorted(ds.groups.tolist()) == sorted(
        f"{p}_{k:03d}" for p in ("rectangle", "triangle", "circle") for k in range(2)
    )
    i = ds.groups.tolist().index("circle_001")
    assert ds.class_names[ds.y[i]] == "circle"
    t = read_demo_csv(demos / "circle_001.csv")
    n = min(500, len(t["x"]))
    assert ds.X[i, 0, :n] == pytest.approx(t["x"][:n], abs=1e-6)
    assert ds.lengths[i] == len(t["x"]) and ds.sample_rate == pytest.approx(100, rel=0.02)


def test_users_own_minimal_recording_is_read_and_bad_files_are_clear(tmp_path):
    n = 300
    t = np.arange(n) * 0.01
    z = np.r_[np.linspace(0.3, 0.1, 100), np.full(n - 100, 0.1)]
    cols = {"timestamp": t, "x": 0.3 + 0.01 * np.cos(t), "y": 0.01 * np.sin(t), "z": z,
            "roll": np.zeros(n), "pitch": np.zeros(n), "yaw": np.full(n, 1.5)}  # fmt: skip
    write_demo_csv(cols, tmp_path / "swirl_1.csv")
    ds = read_demonstrations(tmp_path, length=100)
    assert ds.class_names == ("swirl",) and ds.X.shape == (1, 6, 100)
    (tmp_path / "bad_2.csv").write_text("timestamp,x,y\n0,1,2\n0.01,1,2\n")
    with pytest.raises(FormatError, match=r"bad_2.csv: missing column\(s\) \['z', 'roll'"):
        read_demonstrations(tmp_path)


def test_template_sizes_fit_the_30mm_opening():
    for name in ("rectangle", "triangle", "circle"):
        pts, _ = template_path(name)
        span = pts.max(axis=0) - pts.min(axis=0)
        assert span.max() == pytest.approx(30.0, abs=0.1)


def test_cli_record_writes_the_requested_pattern(tmp_path):
    from typer.testing import CliRunner

    from assemblykit.teach._cli import app

    res = CliRunner().invoke(
        app, ["record", "--pattern", "circle", "--n", "2", "--out", str(tmp_path), "--json"]
    )
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in tmp_path.glob("*.csv")) == [
        "circle_000.csv", "circle_000_raw.csv", "circle_001.csv", "circle_001_raw.csv"
    ]  # fmt: skip
    bad = CliRunner().invoke(app, ["record", "--pattern", "star", "--out", str(tmp_path)])
    assert bad.exit_code == 2 and "patterns must be" in bad.output

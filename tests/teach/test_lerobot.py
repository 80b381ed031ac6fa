"""LeRobot v3.0 export read back with plain pyarrow."""

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from assemblykit.errors import FormatError
from assemblykit.teach.demonstrations import (
    JOINT_COLUMNS,
    TeachConfig,
    read_demo_csv,
    record_demonstrations,
)
from assemblykit.teach.lerobot import export_lerobot, read_lerobot


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    demos = tmp_path_factory.mktemp("demos")
    record_demonstrations(TeachConfig(n_per_class=1, seed=2), demos)
    out = tmp_path_factory.mktemp("lerobot") / "ds"
    export_lerobot(demos, out)
    return demos, out


def test_layout_and_info_follow_lerobot_v3(exported):
    _, out = exported
    for rel in ("meta/info.json", "meta/stats.json", "meta/tasks.parquet",
                "meta/episodes/chunk-000/file-000.parquet", "data/chunk-000/file-000.parquet"):  # fmt: skip
        assert (out / rel).is_file(), rel
    info = json.loads((out / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0"
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["fps"] == 100 and info["total_episodes"] == 3 and info["total_tasks"] == 3
    assert info["splits"] == {"train": "0:3"}
    assert info["features"]["observation.state"]["shape"] == [6]
    for key in ("timestamp", "frame_index", "episode_index", "index", "task_index"):
        assert key in info["features"]


def test_export_reads_back_equal(exported):
    demos, out = exported
    d = read_lerobot(out)
    data, eps, tasks = d["data"].to_pydict(), d["episodes"].to_pydict(), d["tasks"].to_pydict()
    assert d["info"]["total_frames"] == len(data["index"]) == eps["dataset_to_index"][-1]
    assert data["index"] == list(range(len(data["index"])))
    for e, task in enumerate(eps["tasks"]):
        pattern = task[0].split()[2]
        csv = read_demo_csv(demos / f"{pattern}_000.csv")
        a, b = eps["dataset_from_index"][e], eps["dataset_to_index"][e]
        assert b - a == eps["length"][e] == len(csv["x"])
        q = np.array(data["observation.state"][a:b])
        assert q == pytest.approx(np.column_stack([csv[c] for c in JOINT_COLUMNS["rad"]]), abs=1e-6)
        pose = np.array(data["observation.ee_pose"][a:b])
        assert pose[:, 2] == pytest.approx(csv["z"], abs=1e-6)
        assert np.array(data["action"][a : b - 1]) == pytest.approx(q[1:])
        assert data["frame_index"][a:b] == list(range(b - a))
        assert set(data["episode_index"][a:b]) == {e}
        t_idx = data["task_index"][a]
        assert tasks["task"][tasks["task_index"].index(t_idx)] == task[0]
        assert np.array(data["timestamp"][a:b]) == pytest.approx(np.arange(b - a) / 100, abs=1e-6)
    stats = d["stats"]["observation.ee_pose"]
    assert stats["count"] == [len(data["index"])]
    assert pq.read_metadata(out / "data/chunk-000/file-000.parquet").num_rows == len(data["index"])


def test_export_refuses_a_non_empty_folder(exported):
    demos, out = exported
    with pytest.raises(FormatError, match="not empty"):
        export_lerobot(demos, out)


def test_cli_export(exported, tmp_path):
    from typer.testing import CliRunner

    from assemblykit.teach._cli import app

    demos, _ = exported
    res = CliRunner().invoke(app, ["export", str(demos), "--out", str(tmp_path / "lr")])
    assert res.exit_code == 0, res.output
    assert read_lerobot(tmp_path / "lr")["info"]["total_episodes"] == 3

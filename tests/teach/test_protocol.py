"""The seed's protocol leaks demonstrations across the split; the group-aware one does not."""

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from assemblykit.errors import ConfigError
from assemblykit.teach._cli import app
from assemblykit.teach.demonstrations import TeachConfig, read_demonstrations, record_demonstrations
from assemblykit.teach.protocol import TeachBenchConfig, protocol_split


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    out = tmp_path_factory.mktemp("demos")
    record_demonstrations(TeachConfig(n_per_class=4, seed=1), out)
    return out


def test_seed_protocol_shares_demonstrations_and_group_protocol_does_not(demos):
    ds = read_demonstrations(demos, length=100)
    cfg = TeachBenchConfig(data=str(demos), models=["random-forest"])
    seed = protocol_split(ds, "seed", 0, cfg)
    assert len(seed.data) == 12 * 6  # 12 demonstrations, x5 augmentation
    assert len(seed.test) == int(np.ceil(0.13 * 72))
    assert seed.leaked_test_fraction > 0.5
    group = protocol_split(ds, "group", 0, cfg)
    assert group.leaked_test_fraction == 0.0
    test_groups = group.data.groups[group.test]
    assert len(set(test_groups)) == len(test_groups)  # untouched originals only
    assert not set(test_groups) & set(group.data.groups[group.train])
    # z-scored with training statistics
    assert group.data.X[group.train].mean(axis=(0, 2)) == pytest.approx(np.zeros(6), abs=1e-4)


def test_config_checks_itself():
    with pytest.raises(ConfigError, match="protocols"):
        TeachBenchConfig(data="x", protocols=["loo"])
    with pytest.raises(ConfigError, match="fractions"):
        TeachBenchConfig(data="x", fractions=[0.5, 0.5])


def test_teach_bench_end_to_end(tmp_path, demos):
    res = CliRunner().invoke(
        app,
        [
            "bench",
            "--data",
            str(demos),
            "--model",
            "random-forest:n_estimators=25",
            "--model",
            "knn-dtw",
            "--seeds",
            "2",
            "--length",
            "80",
            "--quick",
            "--json",
            "--out",
            str(tmp_path),
        ],  # fmt: skip
    )
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert set(doc["protocols"]) == {"seed", "group"}
    assert [s["spec"] for s in doc["survival"]] == ["random-forest:n_estimators=25", "knn-dtw"]
    run = Path(doc["run_dir"])
    assert run.is_relative_to(tmp_path)
    for name in ("report.md", "report.html", "metrics.json", "results.csv", "config.toml"):
        assert (run / name).is_file()
    md = (run / "report.md").read_text()
    assert "How much accuracy survives the group-aware split" in md
    assert "per-class precision / recall / F1" in md
    seed_models = doc["protocols"]["seed"]["models"]
    assert all(len(m["confusion_matrix"]) == 3 for m in seed_models)
    for s in doc["survival"]:
        assert 0 <= s["group_aware_accuracy"] <= 1 and s["paired_test"]["n"] == 2
    assert doc["protocols"]["seed"]["leaked_test_fraction"] > 0.5
    assert doc["protocols"]["group"]["leaked_test_fraction"] == 0.0


def test_bench_runs_the_teach_protocols_on_a_recording_folder(tmp_path, demos):
    from assemblykit.cli import app as main_app

    args = ["bench", "--dataset", str(demos), "--protocol", "teach", "--model", "knn-dtw",
            "--seeds", "2", "--quick", "--out", str(tmp_path)]  # fmt: skip
    res = CliRunner().invoke(main_app, [*args, "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert set(doc["protocols"]) == {"seed", "group"}
    (row,) = doc["survival"]
    assert row["spec"] == "knn-dtw" and 0 <= row["group_aware_accuracy"] <= 1
    res = CliRunner().invoke(main_app, args)
    assert res.exit_code == 0 and "retained" in res.output

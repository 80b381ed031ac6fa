"""End-to-end bench runs: the published UCR figures, the run directory and the CLI."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from assemblykit.cli import app
from assemblykit.data import Dataset
from assemblykit.errors import ConfigError, DataError
from assemblykit.tasks.bench import BenchConfig, run_bench


def test_gunpoint_reproduces_published_1nn_dtw_and_ed_exactly(tmp_path):
    runner = CliRunner()
    res = runner.invoke(
        app,
        [
            "bench",
            "--dataset",
            "GunPoint",
            "--model",
            "knn-dtw:window=1.0",
            "--model",
            "knn-dtw:window=0",
            "--split",
            "archive",
            "--json",
            "--out",
            str(tmp_path),
        ],
    )
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    acc = {m["spec"]: m["test_accuracy"] for m in doc["models"]}
    # UCR archive: 1NN-DTW (full window) error 0.0933, 1NN-ED error 0.0867 on 150 test series
    assert acc["knn-dtw:window=1.0"] == pytest.approx(136 / 150, abs=1e-12)
    assert round(acc["knn-dtw:window=1.0"], 4) == 0.9067
    assert round(acc["knn-dtw:window=0"], 4) == 0.9133
    for m in doc["models"]:
        for key in (
            "spec",
            "test_accuracy",
            "test_accuracy_ci95",
            "fit_seconds",
            "predict_seconds",
        ):
            assert key in m
        lo, hi = m["test_accuracy_ci95"]  # deterministic model: zero-width interval over 3 seeds
        assert lo == pytest.approx(hi)
    run = doc["run_dir"]
    for name in (
        "config.toml",
        "results.csv",
        "metrics.json",
        "report.md",
        "report.html",
        "accuracy_ci.png",
    ):
        assert (tmp_path / run.split(str(tmp_path))[-1].lstrip("/") / name).exists(), name
    assert BenchConfig.from_toml(f"{run}/config.toml").models == [
        "knn-dtw:window=1.0",
        "knn-dtw:window=0",
    ]


def test_stratified_and_group_splits_on_a_saved_dataset(tmp_path):
    rng = np.random.default_rng(0)
    n = 60
    y = np.arange(n) % 2
    t = np.linspace(0, 1, 40)
    X = np.sin(2 * np.pi * (2 + 3 * y[:, None]) * t) + 0.1 * rng.normal(size=(n, 40))
    path = Dataset(X=X, y=y, class_names=["slow", "fast"], groups=np.arange(n) // 3).save(
        tmp_path / "d.h5"
    )
    for split in ("stratified", "group"):
        doc = run_bench(
            BenchConfig(
                dataset=str(path),
                models=["knn-dtw:window=0.1"],
                split=split,
                seeds=2,
                out=str(tmp_path),
                figures=False,
            ),
            progress=False,
        )
        m = doc["models"][0]
        assert m["n_seeds"] == 2 and m["test_accuracy"] > 0.9
    with pytest.raises(DataError, match="no official train/test split"):
        run_bench(
            BenchConfig(dataset=str(path), models=["knn-dtw"], split="archive", out=str(tmp_path))
        )


def test_bad_bench_input_is_a_clear_cli_error(tmp_path):
    runner = CliRunner()
    res = runner.invoke(
        app, ["bench", "--dataset", "NoSuchSet", "--model", "knn-dtw", "--out", str(tmp_path)]
    )
    assert res.exit_code == 2 and "NoSuchSet" in res.output
    res = runner.invoke(
        app, ["bench", "--dataset", "GunPoint", "--model", "no-such-model", "--out", str(tmp_path)]
    )
    assert res.exit_code == 2 and "unknown model 'no-such-model'" in res.output
    with pytest.raises(ConfigError, match="split must be one of"):
        BenchConfig(dataset="GunPoint", models=["knn-dtw"], split="random")


def test_bench_config_file_needs_no_dataset_flag_and_flags_given_override_it(tmp_path):
    import tomllib

    toml = tmp_path / "b.toml"
    toml.write_text(
        'dataset = "GunPoint"\nmodels = ["knn-dtw:window=0"]\nsplit = "archive"\nseeds = 3\n'
        f'out = "{tmp_path / "from_file"}"\n'
    )
    runner = CliRunner()
    res = runner.invoke(app, ["bench", "--config", str(toml), "--seeds", "1", "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    used = tomllib.loads((tmp_path / doc["run_dir"] / "config.toml").read_text())
    assert used["dataset"] == "GunPoint" and used["models"] == ["knn-dtw:window=0"]
    assert used["seeds"] == 1  # the flag given
    assert used["split"] == "archive" and str(tmp_path / "from_file") in doc["run_dir"]
    assert round(doc["models"][0]["test_accuracy"], 4) == 0.9133  # UCR 1NN-ED on GunPoint

    # a flag left at its default does not replace the file's value
    res = runner.invoke(
        app, ["bench", "--config", str(toml), "--model", "knn-dtw:window=1.0", "--json"]
    )
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    used = tomllib.loads((tmp_path / doc["run_dir"] / "config.toml").read_text())
    assert used["models"] == ["knn-dtw:window=1.0"] and used["seeds"] == 3

    # a file's true switch is turned off by the --no- form of its flag
    toml.write_text(toml.read_text() + "znormalise = true\n")
    res = runner.invoke(app, ["bench", "--config", str(toml), "--seeds", "1", "--json"])
    doc = json.loads(res.stdout)
    assert tomllib.loads((tmp_path / doc["run_dir"] / "config.toml").read_text())["znormalise"]
    res = runner.invoke(
        app, ["bench", "--config", str(toml), "--seeds", "1", "--no-znormalise", "--json"]
    )
    doc = json.loads(res.stdout)
    used = tomllib.loads((tmp_path / doc["run_dir"] / "config.toml").read_text())
    assert used["znormalise"] is False

    res = runner.invoke(app, ["bench", "--model", "knn-dtw", "--out", str(tmp_path)])
    assert res.exit_code == 2 and "bench needs --dataset and --model" in res.output


def test_the_journal_key_of_a_folder_dataset_follows_its_files(tmp_path):
    # teaching demonstrations are a folder of CSVs: a changed or added file is another run
    from assemblykit.tasks.bench import run_key

    demos = tmp_path / "demos"
    demos.mkdir()
    (demos / "circle_000.csv").write_text("t,x,y\n0,0,0\n0.01,1,0\n")
    cfg = BenchConfig(dataset=str(demos), models=["knn-dtw"])
    key = run_key(cfg)
    assert run_key(cfg) == key
    (demos / "circle_000.csv").write_text("t,x,y\n0,0,0\n0.01,2,0\n")
    changed = run_key(cfg)
    assert changed != key
    (demos / "line_000.csv").write_text("t,x,y\n0,0,0\n")
    assert run_key(cfg) not in (key, changed)


def test_the_journal_key_of_an_hdf5_dataset_follows_its_samples_not_its_bytes(
    tmp_path, reencode_h5
):
    # another h5py / HDF5 build writes the same samples to other bytes: the same run
    from assemblykit.data import save_dataset
    from assemblykit.tasks.bench import run_key

    rng = np.random.default_rng(0)
    ds = Dataset(X=rng.normal(size=(10, 2, 16)), y=np.arange(10) % 2)
    p = save_dataset(ds, tmp_path / "d.h5")
    key = run_key(BenchConfig(dataset=str(p), models=["knn-dtw"]))
    other = tmp_path / "other" / "d.h5"
    other.parent.mkdir()
    reencode_h5(p, other)  # contiguous, no gzip: other bytes
    assert other.read_bytes() != p.read_bytes()
    moved = tmp_path / "d2.h5"
    other.replace(moved)
    p.unlink()
    moved.replace(p)  # the same path, other bytes, the same samples
    assert run_key(BenchConfig(dataset=str(p), models=["knn-dtw"])) == key
    X = ds.X.copy()
    X[3, 1, 7] += 1.0
    save_dataset(Dataset(X=X, y=ds.y), p)
    assert run_key(BenchConfig(dataset=str(p), models=["knn-dtw"])) != key
    csv = tmp_path / "s.csv"  # not an assemblykit dataset: keyed by its bytes
    csv.write_text("a\n1\n")
    k1 = run_key(BenchConfig(dataset=str(csv), models=["knn-dtw"]))
    csv.write_text("a\n2\n")
    assert run_key(BenchConfig(dataset=str(csv), models=["knn-dtw"])) != k1

"""``bench`` on regressors: seed 003 Table-1/Table-2 analogues, mm units, image models."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from assemblykit.cli import app
from assemblykit.data import Dataset
from assemblykit.errors import ConfigError, DataError
from assemblykit.tasks.bench import BenchConfig, model_input, run_bench

LINEAR = "dnn-regression:hidden_units=32,reduce=flatten,max_epochs=60,lr=0.01,batch_size=16"
MAX_OFFSET_MM = 2.6


@pytest.fixture(scope="module")
def linear_path(tmp_path_factory):
    """Targets linear in 8 features plus small noise (2 axes, in N), 40 groups of 4."""
    rng = np.random.default_rng(0)
    n, n_features = 160, 8
    X = rng.normal(size=(n, 1, n_features)).astype(np.float32)
    W = rng.normal(size=(n_features, 2))
    T = (X[:, 0] @ W + 0.05 * rng.normal(size=(n, 2))).astype(np.float32)
    ds = Dataset(
        X=X, targets=T, target_names=("fx", "fy"), target_units=("N", "N"), groups=np.arange(n) // 4
    )
    return ds.save(tmp_path_factory.mktemp("lin") / "linear.h5")


def _shifted_pairs(n: int = 40, size: int = 32, seed: int = 0) -> Dataset:
    """mpcc-like images (n, 16, H, W): ref cam_x/cam_y RGB, dev = ref shifted by (dx, dy) px,
    then 4 mask channels; targets = shift scaled to [0, 1] as mpcc's meta['target_scale']."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:size, :size]
    ref = np.zeros((6, size, size), np.uint8)
    ref[:, (yy - size / 2) ** 2 + (xx - size / 2) ** 2 < 36] = 220
    shifts = rng.integers(-4, 5, size=(n, 2))
    images = np.zeros((n, 16, size, size), np.uint8)
    for i, (dx, dy) in enumerate(shifts):
        images[i, :6] = ref
        images[i, 6:12] = np.roll(ref, (int(dy), int(dx)), axis=(1, 2))
        images[i, 12:] = images[i, [0, 3, 6, 9]] > 0
    d_mm = shifts * (MAX_OFFSET_MM / 4)
    names = [f"{p}_{c}_{k}" for p in ("ref", "dev") for c in ("cam_x", "cam_y") for k in "RGB"]
    names += [f"{p}_{c}_mask" for p in ("ref", "dev") for c in ("cam_x", "cam_y")]
    return Dataset(
        X=np.zeros((n, 1, 1), np.float32),
        targets=((d_mm + MAX_OFFSET_MM) / (2 * MAX_OFFSET_MM)).astype(np.float32),
        target_names=("dx", "dy"),
        target_units=("1", "1"),
        images=images,
        groups=np.arange(n) // 2,
        channel_names=("none",),
        channel_units=("",),
        meta={"image_layout": names, "target_scale": {"max_offset_mm": MAX_OFFSET_MM}},
    )


def test_linear_regressor_beats_target_spread_and_cis_bracket_means(linear_path, tmp_path):
    doc = run_bench(
        BenchConfig(
            dataset=str(linear_path), models=[LINEAR], split="group", seeds=3, device="cpu",
            out=str(tmp_path), figures=False,
        ),
        progress=False,
    )  # fmt: skip
    assert doc["task"] == "regression" and doc["axes"] == ["fx", "fy"]
    assert doc["physical_unit"] is None  # no target_scale: errors stay in the targets' N
    (m,) = doc["models"]
    std = Dataset.load(linear_path).targets.std(axis=0)
    for k, a in enumerate(("fx", "fy")):
        assert m[f"mae_{a}"] < 0.15 * std[k]
        for key in (f"mae_{a}", f"max_abs_error_{a}", f"rmse_{a}", "response_ms"):
            lo, hi = m[f"{key}_ci95"]
            assert lo <= m[key] <= hi and len(m[f"{key}_per_seed"]) == 3
        assert m[f"min_abs_error_{a}"] <= m[f"mae_{a}"] <= m[f"rmse_{a}"] <= m[f"max_abs_error_{a}"]
    # 8*32+32 + 32*2+2 weights of the dense net
    assert m["n_parameters"] == 8 * 32 + 32 + 32 * 2 + 2
    assert 0 < m["response_ms"] < 1000

    # the reference: the training median on the same splits, computed here by hand
    from assemblykit.tasks.bench import regression_splits

    ds = Dataset.load(linear_path)
    ref = doc["reference"]
    assert ref["spec"] == "training median (reference)" and ref["n_seeds"] == 3
    for seed, (train, test) in enumerate(regression_splits(ds, BenchConfig(
            dataset=str(linear_path), models=[LINEAR], split="group", seeds=3))):  # fmt: skip
        want = np.abs(ds.targets[test] - np.median(ds.targets[train], axis=0)).mean(axis=0)
        np.testing.assert_allclose([ref["mae_fx_per_seed"][seed], ref["mae_fy_per_seed"][seed]],
                                   want, rtol=1e-6)  # fmt: skip
    assert all(m[f"mae_{a}"] < 0.3 * ref[f"mae_{a}"] for a in ("fx", "fy"))


def test_group_split_keeps_groups_apart_and_random_split_is_regressor_only(linear_path, tmp_path):
    from assemblykit.tasks.bench import regression_splits

    ds = Dataset.load(linear_path)
    cfg = BenchConfig(dataset=str(linear_path), models=[LINEAR], split="group", seeds=2)
    for train, test in regression_splits(ds, cfg):
        assert not set(ds.groups[train]) & set(ds.groups[test])
        assert abs(len(test) / len(ds) - cfg.test_size) < 0.05
    cfg = BenchConfig(dataset=str(linear_path), models=[LINEAR], split="random", seeds=2)
    (tr0, te0), (tr1, te1) = regression_splits(ds, cfg)
    assert len(te0) == 40 and sorted({*tr0, *te0}) == list(range(160))
    assert not np.array_equal(te0, te1)  # one shuffle per seed
    with pytest.raises(ConfigError, match="for regressors"):
        regression_splits(ds, BenchConfig(dataset="x", models=[LINEAR], split="stratified"))
    with pytest.raises(ConfigError, match="for classifiers"):
        BenchConfig(dataset="x", models=["knn-dtw"], split="random")


def test_mixed_classifier_and_regressor_specs_are_refused(linear_path, tmp_path):
    cfg = BenchConfig(
        dataset=str(linear_path), models=["knn-dtw", LINEAR], split="group", out=str(tmp_path)
    )
    with pytest.raises(ConfigError, match=r"'knn-dtw' \(classifier\).*\(regressor\)"):
        run_bench(cfg, progress=False)
    res = CliRunner().invoke(
        app,
        ["bench", "--dataset", str(linear_path), "--model", "knn-dtw", "--model", LINEAR,
         "--split", "group", "--out", str(tmp_path)],
    )  # fmt: skip
    assert res.exit_code == 2 and "run one bench per kind" in res.output


def test_regressors_need_targets(tmp_path):
    path = Dataset(X=np.zeros((8, 1, 4), np.float32), y=np.arange(8) % 2).save(tmp_path / "c.h5")
    with pytest.raises(DataError, match="no regression targets"):
        run_bench(
            BenchConfig(dataset=str(path), models=[LINEAR], split="random", out=str(tmp_path)),
            progress=False,
        )


def test_image_model_drops_mask_channels():
    ds = _shifted_pairs(4)
    assert model_input("vgg16-fc", ds).shape == (4, 12, 32, 32)
    assert model_input(LINEAR, ds) is ds.X


def test_siamese_bench_through_cli_writes_tables_figures_and_mm(tmp_path):
    path = _shifted_pairs().save(tmp_path / "pairs.h5")
    spec = "vgg16-fc:config=tiny,max_epochs=3,batch_size=8"
    res = CliRunner().invoke(
        app,
        ["bench", "--dataset", str(path), "--model", spec, "--split", "group", "--seeds", "2",
         "--test-size", "0.25", "--device", "cpu", "--json", "--out", str(tmp_path / "runs")],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["physical_unit"] == "mm" and doc["target_scale"]["max_offset_mm"] == 2.6
    (m,) = doc["models"]
    assert m["input"] == "images" and m["network_config"] == "tiny"
    for a in ("dx", "dy"):
        # t = (d + 2.6) / 5.2 is linear: every error in mm is 5.2 times the scaled one
        for s in ("mae", "max_abs_error", "min_abs_error", "rmse"):
            np.testing.assert_allclose(
                m[f"{s}_{a}_mm_per_seed"], 5.2 * np.array(m[f"{s}_{a}_per_seed"]), rtol=1e-5
            )
    assert m["n_parameters"] > 1000 and m["response_ms"] > 0
    run = doc["run_dir"]
    names = ("config.toml", "results.csv", "metrics.json", "report.md", "report.html")
    for name in (*names, "mae_ci.png", "pred_vs_true_00.png", "learning_curves.png"):
        assert (tmp_path / "runs" / run.split("runs/")[-1] / name).exists(), name
    report = open(f"{run}/report.md").read()
    assert "Table 1 analogue" in report and "Table 2 analogue" in report
    assert "dx max AE [mm]" in report and "network config tiny" in report
    assert "training median (reference)" in report and "dx MAE / reference" in report
    assert doc["reference"]["mae_dx_mm"] > 0
    assert json.load(open(f"{run}/metrics.json"))["models"][0]["mae_dx_mm"] == m["mae_dx_mm"]


@pytest.mark.parametrize(
    "path",
    sorted((Path(__file__).parents[2] / "benchmarks" / "configs").glob("*.toml")),
    ids=lambda p: p.name,
)
def test_shipped_bench_configs_load_and_name_registered_regressors(path):
    """benchmarks/configs/*.toml (the caec Tables 1-2 runs and their data) stay loadable:
    every model is a registered regressor that accepts its parameters, and the split keeps
    episodes whole."""
    from assemblykit.registry import MODELS, parse_spec
    from assemblykit.sim.caec import CaecConfig

    if path.name.startswith("simulate_caec"):
        cfg = CaecConfig.from_toml(path)
        assert cfg.n_episodes * cfg.samples_per_episode >= 6000 and cfg.height == 64
        return
    if path.name.startswith("simulate_mpcc"):  # the aligner's data: seed 003's 12,000 pairs
        from assemblykit.sim.mpcc import MpccConfig

        cfg = MpccConfig.from_toml(path)
        assert cfg.n_episodes * cfg.samples_per_episode == 12000 and cfg.height == cfg.width
        return
    cfg = BenchConfig.from_toml(path)
    assert cfg.split == "group" and cfg.sequences and cfg.seeds >= 3
    for spec in cfg.models:
        name, params = parse_spec(spec)
        assert MODELS.get(name).tags["kind"] == "regressor", spec
        est = MODELS.create(name, **params)
        got = est.get_params()
        assert all(got[k] == v for k, v in params.items()), spec


def test_parallel_fits_score_as_sequential_ones_at_the_same_thread_count(linear_path, tmp_path):
    # --workers 2 on this 2-CPU machine: one torch thread per worker; the same fits in this
    # process on one thread give the same numbers, and the run directory is complete
    import torch

    from assemblykit.sim.record import available_cpus

    def cfg(out):
        return BenchConfig(dataset=str(linear_path), models=[LINEAR, LINEAR.replace("=32", "=8")],
                           split="group", seeds=2, device="cpu", out=str(tmp_path / out),
                           figures=False)  # fmt: skip

    threads = torch.get_num_threads()
    torch.set_num_threads(max(1, available_cpus() // 2))
    try:
        ref = run_bench(cfg("seq"), progress=False)
    finally:
        torch.set_num_threads(threads)
    doc = run_bench(cfg("par"), progress=False, workers=2)
    assert torch.get_num_threads() == threads  # the workers' setting stays in the workers
    for a, b in zip(ref["models"], doc["models"], strict=True):
        assert a["spec"] == b["spec"] and a["n_seeds"] == b["n_seeds"] == 2
        assert a["mae_fx_per_seed"] == b["mae_fx_per_seed"]
        assert a["mae_fy_per_seed"] == b["mae_fy_per_seed"]
    assert doc["paired_tests"] == ref["paired_tests"]
    with pytest.raises(ConfigError, match="workers"):
        run_bench(cfg("bad"), progress=False, workers=0)


def test_reuse_copies_the_same_fits_from_another_run_and_refuses_other_runs(linear_path, tmp_path):
    # two tables sharing a model (seed 002 Tables 1 and 2): the second copies its fits
    small = LINEAR.replace("=32", "=8")
    big = LINEAR.replace("=32", "=48")

    def cfg(models, out, **kw):
        return BenchConfig(dataset=str(linear_path), models=models, split="group", seeds=2,
                           device="cpu", out=str(tmp_path / out), figures=False, **kw)  # fmt: skip

    first = run_bench(cfg([LINEAR, small], "a"), progress=False)
    src = first["run_dir"]
    second = run_bench(cfg([big, LINEAR], "b"), progress=False, reuse=[src])
    assert second["reused_fits"] == {f"{LINEAR} seed 0": src, f"{LINEAR} seed 1": src}
    a = next(m for m in first["models"] if m["spec"] == LINEAR)
    b = next(m for m in second["models"] if m["spec"] == LINEAR)
    # copied, not refitted: even the wall-clock fit times are the same
    assert a["fit_seconds_per_seed"] == b["fit_seconds_per_seed"]
    assert a["mae_fx_per_seed"] == b["mae_fx_per_seed"]
    assert next(m for m in second["models"] if m["spec"] == big)["n_seeds"] == 2  # fitted
    assert first["reused_fits"] == {}

    # another test fraction: other fits, refused with what differs
    with pytest.raises(ConfigError, match="test_size"):
        run_bench(cfg([LINEAR], "c", test_size=0.5), progress=False, reuse=[src])
    # not a run directory
    with pytest.raises(ConfigError, match="not a bench run"):
        run_bench(cfg([LINEAR], "d"), progress=False, reuse=[tmp_path])
    # the same path with other samples: the source's journal key no longer matches
    ds = Dataset.load(linear_path)
    other = dataclasses.replace(ds, targets=ds.targets + 1.0).save(tmp_path / "lin.h5")
    with pytest.raises(ConfigError, match="other dataset content"):
        run_bench(
            BenchConfig(dataset=str(other), models=[LINEAR], split="group", seeds=2,
                        device="cpu", out=str(tmp_path / "e"), figures=False),
            progress=False, reuse=[src],
        )  # fmt: skip

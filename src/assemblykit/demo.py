"""``make demo``: every task that has landed, in quick configs, on shipped real data and
the embedded digital twin. Writes ``runs/demo/<timestamp>/report.md`` (+ ``.html``) that
links each stage's own run directory, and prints where it is.

Run with ``python -m assemblykit.demo [--out runs] [--only STAGE ...]``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path

from assemblykit.evaluate import Report, make_run_dir

Stage = Callable[[Path, Report], None]
STAGES: dict[str, Stage] = {}


def stage(name: str) -> Callable[[Stage], Stage]:
    def deco(fn: Stage) -> Stage:
        STAGES[name] = fn
        return fn

    return deco


@stage("encodings")
def _encodings(root: Path, rep: Report) -> None:
    from assemblykit.data._loaders import load
    from assemblykit.encode.gallery import draw_gallery

    ds = load("GunPoint")
    path = draw_gallery(
        ds.X,
        ds.y,
        ds.class_names,
        ["rp", "gasf", "gadf", "mtf"],
        root / "gallery_gunpoint.png",
        n_per_class=2,
        title="GunPoint",
    )
    rep.heading("Encodings (seed 000 §3.7) on GunPoint")
    rep.figure(path, "GunPoint series and their RP, GASF, GADF and MTF images, per class")


@stage("knn-dtw")
def _knn_dtw(root: Path, rep: Report) -> None:
    from assemblykit.tasks.bench import BenchConfig, run_bench

    windows = (0.0, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0)
    cfg = BenchConfig(
        dataset="GunPoint",
        models=[f"knn-dtw:window={w}" for w in windows],
        split="archive",
        seeds=1,
        out=str(root / "runs"),
    )
    doc = run_bench(cfg)
    rep.heading("kNN-DTW Sakoe-Chiba window sweep (GunPoint, official split)")
    rep.text("UCR archive published: 1NN-ED 0.9133, 1NN-DTW (full window) 0.9067.")
    rep.table(
        ["model", "test accuracy", "fit+predict s"],
        [
            [m["spec"], m["test_accuracy"], m["fit_seconds"] + m["predict_seconds"]]
            for m in doc["models"]
        ],
    )
    _plot_sweep(
        root / "knn_dtw_window_sweep.png", windows, [m["test_accuracy"] for m in doc["models"]]
    )
    rep.figure(root / "knn_dtw_window_sweep.png", "test accuracy vs Sakoe-Chiba window (fraction)")
    rep.text(f"run directory: {doc['run_dir']}")


SEED000_MODELS = [
    "rp-cnn:head=softmax",
    "rp-cnn:head=l2svm,optimizer=adam",
    "rp-cnn:head=l2svm,optimizer=sgd",
    "gasf-cnn",
    "gadf-cnn",
    "mtf-cnn",
    "lstm",
    "knn-dtw:window=0.1",
    "minirocket",
    "inceptiontime",
    "lstm-fcn",
]


@stage("zoo")
def _zoo(root: Path, rep: Report) -> None:
    from assemblykit.tasks.bench import BenchConfig, run_bench

    cfg = BenchConfig(
        dataset="GunPoint",
        models=SEED000_MODELS,
        split="archive",
        seeds=2,
        quick=True,
        out=str(root / "runs"),
    )
    doc = run_bench(cfg)
    rep.heading("Seed 000's comparison plus strong baselines (GunPoint, quick mode, 2 seeds)")
    rep.text(
        "Quick mode caps training at 20 epochs and encodes series after PAA to 64 points: "
        "figures show the pipeline works, not the models' best accuracy (see "
        "benchmarks/zoo.py for the paper configurations)."
    )
    rep.table(
        ["model", "test acc", "95% CI", "mean class acc", "test loss", "fit s"],
        [
            [
                m["spec"],
                m["test_accuracy"],
                m["test_accuracy_ci95"],
                m["mean_class_accuracy"],
                m["test_loss"],
                m["fit_seconds"],
            ]
            for m in doc["models"]
        ],
    )
    rep.figure(Path(doc["run_dir"]) / "accuracy_ci.png", "test accuracy with 95% CI")
    rep.text(f"full report: {doc['run_dir']}/report.html")


@stage("twin")
def _twin(root: Path, rep: Report) -> None:
    from assemblykit.sim.btb import BtbConfig, simulate_btb
    from assemblykit.sim.peg import PegConfig, plot_peg_traces, simulate_peg, traces_path
    from assemblykit.tasks.bench import BenchConfig, run_bench

    data = root / "data"
    btb = simulate_btb(BtbConfig.quick(repetitions=2), data / "btb.h5", workers=2)
    rep.heading("Digital twin I: board-to-board connector (seed 000 protocol, quick grid)")
    rep.figure(
        _btb_traces(btb, root / "btb_force_traces.png"),
        "tared Fz during the push, per alignment class (thin: pushes, thick: mean)",
    )
    doc = run_bench(
        BenchConfig(
            dataset=str(data / "btb.h5"),
            models=["rp-cnn", "knn-dtw:window=0.2", "lstm", "minirocket"],
            split="group",
            seeds=3,
            quick=True,
            out=str(root / "runs"),
        )
    )
    rep.text(
        f"{len(btb)} pushes; classes {list(btb.class_names)}. Models compared with a "
        "group-aware split (repeated pushes at one grid point stay on one side)."
    )
    rep.table(
        ["model", "test acc", "95% CI", "mean class acc"],
        [
            [m["spec"], m["test_accuracy"], m["test_accuracy_ci95"], m["mean_class_accuracy"]]
            for m in doc["models"]
        ],
    )
    rep.text(f"bench report: {doc['run_dir']}/report.html")
    peg = simulate_peg(PegConfig.quick(), data / "peg.h5", workers=2, verbose=False)
    from assemblykit.data import load_dataset

    fig = plot_peg_traces(load_dataset(traces_path(data / "peg.h5")), root / "peg_traces.png")
    rep.heading("Digital twin I: peg-in-hole on the 7-DoF arm (seed 001 protocol, quick grid)")
    rep.text(f"{len(peg)} error positions; hold-window channels {list(peg.channel_names)}.")
    rep.figure(fig, "wrist force/torque around contact, per error area")


@stage("peg")
def _peg(root: Path, rep: Report) -> None:
    import numpy as np

    from assemblykit.control.trials import PegTrialConfig, run_peg_trials
    from assemblykit.data import load_dataset
    from assemblykit.sim.peg import PegConfig, simulate_peg
    from assemblykit.tasks.bench import BenchConfig, run_bench
    from assemblykit.tasks.peg import split_positions, train_predictor

    data = root / "data"
    # the seed's 11 x 11 grid (4 mm steps), with the quick protocol's faster descent and hold
    simulate_peg(PegConfig.quick(grid_step_mm=4.0), data / "peg_grid.h5", workers=2, verbose=False)
    ds = load_dataset(data / "peg_grid.h5")
    rep.heading("Peg-in-hole (seed 001): models, input ablation and the closed loop (quick)")
    doc = run_bench(
        BenchConfig(
            dataset=str(data / "peg_grid.h5"), models=["dnn-regression"],
            protocol="peg-ablation", seeds=3, quick=True, out=str(root / "runs"),
        ),
        progress=False,
    )  # fmt: skip
    rep.text(
        f"{len(ds)} error positions (±20 mm, 4 mm grid). Input ablation (seed 001 §4.3) on "
        "held-out positions, 3 seeds, quick training: test MAE [mm] of the error-vector "
        "regressor (the 9-area classifier and tuning run with `assemblykit bench "
        "--protocol peg-ablation` / `assemblykit tune`; slower on a CPU)."
    )
    rep.table(
        ["model", "inputs", "score", "mean", "95% CI"],
        [[r["spec"], r["inputs"], r["metric"], r[r["metric"]], r[r["metric"] + "_ci95"]]
         for r in doc["rows"]],
    )  # fmt: skip
    rep.text(f"ablation report: {doc['run_dir']}/report.html")
    tr, va, _ = split_positions(ds, random_state=0)
    pred_dir = root / "runs" / "peg-predictor"
    train_predictor(
        ds, "dnn-regression", pred_dir, inputs="joint_torques", quick=True, seed=0,
        train_idx=np.concatenate([tr, va]),
    )  # fmt: skip
    trials = run_peg_trials(
        PegTrialConfig(model=str(pred_dir), trials=4, seed=0, workers=2, examples=2,
                       out=str(root / "runs")),
        progress=False,
    )  # fmt: skip
    rep.text(
        "Closed loop on the twin: 4 start states uniform in ±20 mm, every strategy on the "
        "same ones, 15 s limit, safety layer at 40 N (joint-torque regressor trained above)."
    )
    rep.table(
        ["strategy", "success", "95% CI (Wilson)", "median s", "peak N", "over-force trials"],
        [[k, s["success_rate"], s["success_rate_ci95"], s["median_seconds"],
          s["peak_force_max"], s["safety_violations"]] for k, s in trials["strategies"].items()],
    )  # fmt: skip
    run = Path(trials["run_dir"])
    for name, caption in (
        ("success_vs_time.png", "success rate vs time"),
        ("example_paths.png", "example XY paths"),
        ("example_forces.png", "example force traces"),
    ):
        if (run / name).exists():
            rep.figure(run / name, caption)
    rep.text(f"trial report: {run}/report.html")


@stage("mpcc")
def _mpcc(root: Path, rep: Report) -> None:
    from assemblykit.control.mpcc import MpccTrialConfig, run_mpcc_trials, train_mpcc_aligner
    from assemblykit.sim.mpcc import MpccConfig, simulate_mpcc

    data = root / "data" / "mpcc.h5"
    cfg = MpccConfig(n_episodes=8, samples_per_episode=10, height=64, width=64)
    simulate_mpcc(cfg, data, workers=2, progress=False, verbose=False)
    spec = "dsnn-resnetsed50-lstm:config=tiny,max_epochs=5,pretrain_epochs=2,batch_size=8"
    aligner = root / "runs" / "mpcc-aligner"
    info = train_mpcc_aligner(data, spec, aligner, quick=True)
    doc = run_mpcc_trials(
        MpccTrialConfig(models=[str(aligner)], trials=3, seed=0, max_attempts=5, workers=2,
                        out=str(root / "runs")),
        progress=False,
    )  # fmt: skip
    rep.heading("Digital twin II (seed 003): multi-pin circular connector, DSNN aligner (tiny)")
    rep.text(
        f"{cfg.n_samples} reference/deviation image pairs at 64 px from the two eye-in-hand "
        f"cameras; {spec} trained for a few epochs (test MAE per axis "
        f"{[round(v, 2) for v in info['test_mae_mm']]} mm: a demo of the pipeline, not of "
        "the accuracy; the CPU and paper configs run with `assemblykit bench`). Three "
        "closed-loop trials from the calibration error distribution of seed 003 §4.2."
    )
    rep.table(
        ["strategy", "success <= 1", "<= 5 buckling attempts", "mean |error| after alignment mm",
         "over-force trials"],
        [[k, v["1"]["rate"], v["5"]["rate"], doc["mean_abs_error_mm"][k],
          doc["safety_violations"][k]] for k, v in doc["success_at"].items()],
    )  # fmt: skip
    run = Path(doc["run_dir"])
    for name, caption in (
        ("vision_panel.png", "raw image, ROI, mask, reference vs deviation"),
        ("alignment_error.png", "alignment error per iteration"),
    ):
        if (run / name).exists():
            rep.figure(run / name, caption)
    rep.text(f"trial report: {run}/report.html")


@stage("caec")
def _caec(root: Path, rep: Report) -> None:
    import numpy as np

    from assemblykit.control.caec import CaecTrialConfig, run_caec_trials, train_caec_model
    from assemblykit.data import load_dataset
    from assemblykit.sim.caec import CaecConfig, plot_caec_samples, simulate_caec
    from assemblykit.tasks.bench import BenchConfig, run_bench

    data = root / "data" / "caec.h5"
    cfg = CaecConfig.quick(n_episodes=12, samples_per_episode=6, height=32, width=32)
    simulate_caec(cfg, data, workers=2, progress=False)
    ds = load_dataset(data)
    fig = plot_caec_samples(ds, root / "data" / "caec.png")
    tiny = "config=tiny,max_epochs=2"
    table1 = ["hv-vgg16-fc", "dssn-convnext-bilstm", "hvdssn"]
    table2 = ["hvdssn-vision-only", "hvdssn-tactile-only", "hvdssn-equal", "hvdssn-concat"]
    doc = run_bench(
        BenchConfig(dataset=str(data), models=[f"{m}:{tiny}" for m in table1 + table2],
                    split="group", seeds=2, sequences=True, device="cpu",
                    out=str(root / "runs")),
        progress=False,
    )  # fmt: skip
    rep.heading("CAEC (seed 002): tactile fingers, HV-DSSN, 125 Hz 6-DoF servo (tiny)")
    rep.text(
        f"{len(ds)} visuo-tactile samples ({cfg.n_episodes} alignment sequences) at 32 px from "
        "the two eye-in-hand cameras and two 4 x 4 three-axis taxel pads (5 N grip, Gaussian "
        "and impulsive taxel noise, Kalman-filtered). Seed 002 Table 1 rows (VGG-16+FC, "
        "DSSN ConvNeXt+BiLSTM, the proposed HV-DSSN) and Table 2 fusions, tiny networks, 2 "
        "epochs, 2 seeds, split by sequence: a demo of the pipeline, not of the accuracy. "
        "The last row predicts, for each sequence, the median of the other sequences' "
        "targets: a model below it has learned something."
    )
    axes = list(ds.target_names)

    def cell(m: dict, a: str) -> str:
        ci = m.get(f"mae_{a}_ci95")
        return f"{m[f'mae_{a}']:.3f}" + (f" [{ci[0]:.3f}, {ci[1]:.3f}]" if ci else "")

    rows = [[m["spec"].split(":")[0], *[cell(m, a) for a in axes]] for m in doc["models"]]
    base = np.zeros(len(axes))
    for g in np.unique(ds.groups):
        mine = ds.groups == g
        base += np.abs(ds.targets[mine] - np.median(ds.targets[~mine], axis=0)).sum(axis=0)
    rows.append(["(median of the other sequences)", *[f"{v:.3f}" for v in base / len(ds)]])
    units = ds.target_units
    rep.table(["model", *[f"{a} MAE [{u}]" for a, u in zip(axes, units, strict=True)]], rows)
    rep.figure(fig, "one sequence: reference and current cameras, tactile images")
    rep.text(f"bench report: {doc['run_dir']}/report.html")

    models = []
    for name in ("hvdssn", "hv-vgg16-fc"):
        out = root / "runs" / f"caec-{name}"
        train_caec_model(data, f"{name}:config=tiny,max_epochs=3", out, quick=True, device="cpu")
        models.append(str(out))
    trials = run_caec_trials(
        CaecTrialConfig(models=models, trials=2, runs=3, seed=0, max_attempts=5, workers=2,
                        out=str(root / "runs")),
        progress=False,
    )  # fmt: skip
    rep.text(
        "Closed loop: 3 runs x 2 start states (6-DoF disturbances up to 2.5 mm / 3 deg plus "
        "an in-grasp kick), the same for every strategy; success after 1 and 5 buckling "
        "iterations, mean over runs."
    )
    rep.table(
        ["strategy", "success <= 1", "<= 5", "over-force trials"],
        [[k, v["1"]["mean"], v["5"]["mean"], trials["safety_violations"][k]]
         for k, v in trials["success_at"].items()],
    )  # fmt: skip
    run = Path(trials["run_dir"])
    for name, caption in (
        ("success_curves.png", "success vs buckling iterations, mean ± std over runs"),
        ("gates.png", "gate values g_v, g_h over one alignment"),
        ("tactile.png", "tactile images, raw and Kalman-filtered"),
    ):
        if (run / name).exists():
            rep.figure(run / name, caption)
    rep.text(f"trial report: {run}/report.html")


@stage("teach")
def _teach(root: Path, rep: Report) -> None:
    from assemblykit.teach.demonstrations import TeachConfig, record_demonstrations
    from assemblykit.teach.protocol import TeachBenchConfig, run_teach_bench
    from assemblykit.teach.replay import replay_report

    demos = root / "data" / "teach"
    files = record_demonstrations(TeachConfig(n_per_class=15), demos, progress=False)
    doc = run_teach_bench(
        TeachBenchConfig(
            data=str(demos),
            models=["random-forest", "minirocket", "knn-dtw:window=0.1"],
            seeds=3,
            quick=True,
            out=str(root / "runs"),
        )
    )
    rep.heading("Teaching (seed 004): 45 simulated demonstrations, seed vs group-aware protocol")
    rep.text(
        "Seed protocol: augment x5, then split 67/20/13 (copies of one demonstration can land "
        "on both sides). Group-aware: split demonstrations first, augment the training side "
        "only. BiLSTM-attention and the other networks run with `assemblykit teach bench` "
        "(slow on a CPU)."
    )
    rep.table(
        ["model", "seed protocol acc", "95% CI", "group-aware acc", "95% CI", "retained"],
        [
            [
                r["spec"],
                r["seed_protocol_accuracy"],
                r["seed_protocol_ci95"],
                r["group_aware_accuracy"],
                r["group_aware_ci95"],
                r["retained"],
            ]
            for r in doc["survival"]
        ],
    )
    rep.text(f"teach report: {doc['run_dir']}/report.html")
    csv = next(f for f in map(Path, files) if f.suffix == ".csv" and not f.stem.endswith("_raw"))
    res = replay_report(csv, payload_kg=0.5)
    rep.table(
        ["replay mode", "RMSE mm (no payload)", "IAE mm s", "RMSE mm (0.5 kg)", "IAE mm s"],
        [
            [
                m,
                res[m]["no_payload"]["rmse_mm"],
                res[m]["no_payload"]["iae"],
                res[m]["payload"]["rmse_mm"],
                res[m]["payload"]["iae"],
            ]
            for m in res
            if isinstance(res[m], dict)
        ],
        caption=f"replay of {csv.name} on the twin arm",
    )


def _btb_traces(ds, path: Path) -> Path:
    import numpy as np

    from assemblykit.evaluate._plots import _plt, _save

    plt = _plt()
    fig, axes = plt.subplots(1, ds.n_classes, figsize=(3.0 * ds.n_classes, 2.8), sharey=True)
    t = np.arange(ds.length) / (ds.sample_rate or 1.0) * 1e3
    for c, ax in enumerate(np.atleast_1d(axes)):
        sel = ds.y == c
        if sel.any():
            ax.plot(t, ds.X[sel, 0].T, color="0.7", lw=0.6)
            ax.plot(t, ds.X[sel, 0].mean(axis=0), lw=2)
        ax.set_title(f"{ds.class_names[c]} (n={int(sel.sum())})", fontsize=9)
        ax.set_xlabel("ms")
    np.atleast_1d(axes)[0].set_ylabel(f"{ds.channel_names[0]} [{ds.channel_units[0]}]")
    fig.tight_layout()
    return _save(fig, path)


def _plot_sweep(path: Path, windows, accs) -> None:
    from assemblykit.evaluate._plots import _plt, _save

    plt = _plt()
    fig, ax = plt.subplots(figsize=(5, 3))
    ax.plot(windows, accs, "o-")
    ax.set_xlabel("window (fraction of length)")
    ax.set_ylabel("test accuracy")
    ax.grid(alpha=0.3)
    _save(fig, path)


def main(argv: list[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default="runs")
    parser.add_argument("--only", nargs="*", choices=sorted(STAGES))
    args = parser.parse_args(argv)
    root = make_run_dir(args.out, "demo")
    rep = Report("assemblykit demo")
    rep.text(
        "Every landed task in its quick configuration. Each stage's own run directory "
        "holds its config.toml, results.csv, metrics.json and figures."
    )
    timings = []
    for name, fn in STAGES.items():
        if args.only and name not in args.only:
            continue
        print(f"== demo stage: {name}", flush=True)
        t0 = time.perf_counter()
        fn(root, rep)
        timings.append([name, time.perf_counter() - t0])
    rep.heading("Stage timings")
    rep.table(["stage", "seconds"], timings)
    md, html = rep.write(root)
    print(f"demo report: {md} (and {html})")
    return md


if __name__ == "__main__":
    main()

"""``assemblykit assemble ...``: closed-loop trials on the digital twin (mounted by the lead)."""

from __future__ import annotations

import json

import typer

from assemblykit.sim.record import RAY_ADDRESS_HELP, WORKERS_HELP, resolve_workers

app = typer.Typer(help="Closed-loop assembly trials on the digital twin.", no_args_is_help=True)


def _fail(exc: Exception) -> None:
    typer.echo(f"error: {exc}", err=True)
    raise typer.Exit(2)


@app.command()
def peg(
    model: str = typer.Option(
        None, "--model", help="Predictor run directory (from `tune` or train_predictor)."
    ),
    trials: int = typer.Option(200, "--trials", help="Start states (each run by every strategy)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the start states and randomisation."),
    strategy: list[str] = typer.Option(
        None,
        "--strategy",
        help="Strategies (repeatable); default search-and-hop, search-and-insert, spiral, straight-descent.",
    ),
    error_mm: float = typer.Option(20.0, "--error-mm", help="Start errors uniform in ±this [mm]."),
    time_limit: float = typer.Option(15.0, "--time-limit", help="Seconds per trial."),
    max_force: float = typer.Option(40.0, "--max-force", help="Safety force limit [N]."),
    workers: str = typer.Option("auto", "--workers", help=WORKERS_HELP),
    ray_address: str = typer.Option(None, "--ray-address", help=RAY_ADDRESS_HELP),
    out: str = typer.Option("runs", "--out", help="Root folder of run directories."),
    no_gif: bool = typer.Option(False, "--no-gif", help="Skip the rendered example GIF."),
    predictor: str = typer.Option(
        "auto", "--predictor", help="auto (ONNX export if present) | torch | onnx."
    ),
    json_out: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
) -> None:
    """Peg-in-hole trials: the learned search-and-insert against spiral and straight descent."""
    from assemblykit.control.trials import PegTrialConfig, run_peg_trials
    from assemblykit.errors import AssemblyKitError

    try:
        workers = resolve_workers(workers)
        names = list(strategy) if strategy else (
            ["search-and-hop", "search-and-insert", "spiral", "straight-descent"] if model else ["spiral", "straight-descent"]
        )  # fmt: skip
        cfg = PegTrialConfig(
            model=model or "", trials=trials, seed=seed, strategies=names, error_mm=error_mm,
            time_limit_s=time_limit, max_force_n=max_force, workers=workers, out=out, gif=not no_gif,
            predictor=predictor,
        )  # fmt: skip
        doc = run_peg_trials(cfg, ray_address=ray_address, progress=not json_out)
    except (AssemblyKitError, ValueError) as exc:
        _fail(exc)
    if json_out:
        typer.echo(json.dumps(doc, indent=2))
        return
    for name, s in doc["strategies"].items():
        ci = s["success_rate_ci95"]
        typer.echo(
            f"{name:20s} success {s['success_rate']:.3f} [{ci[0]:.3f}, {ci[1]:.3f}] (Wilson)  "
            f"median {s['median_seconds'] if s['median_seconds'] is not None else float('nan'):.2f} s  "
            f"peak {s['peak_force_max']:.1f} N  over-force trials {s['safety_violations']}  "
            f"safety stops {s.get('safety_stops', 0)}"
        )
    typer.echo(f"wrote {doc['run_dir']}")


@app.command()
def btb(
    model: str = typer.Option(
        ..., "--model", help="Predictor directory of a BtB region classifier."
    ),
    trials: int = typer.Option(200, "--trials"),
    seed: int = typer.Option(0, "--seed"),
    max_force: float = typer.Option(
        40.0, "--max-force", help="Force limit per push [N] (seed 000: 40 N)."
    ),
    workers: str = typer.Option("auto", "--workers", help=WORKERS_HELP),
    ray_address: str = typer.Option(None, "--ray-address", help=RAY_ADDRESS_HELP),
    out: str = typer.Option("runs", "--out"),
    predictor: str = typer.Option(
        "auto", "--predictor", help="auto (ONNX export if present) | torch | onnx."
    ),
    json_out: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
) -> None:
    """BtB connector mating (seed 000 §4.6.2): probe, region, correct, mate; vs blind mating."""
    from assemblykit.control.trials import run_btb_trials
    from assemblykit.errors import AssemblyKitError

    try:
        workers = resolve_workers(workers)
        doc = run_btb_trials(
            model, trials=trials, seed=seed, max_force_n=max_force, workers=workers,
            ray_address=ray_address, out=out, progress=not json_out, predictor=predictor,
        )  # fmt: skip
    except (AssemblyKitError, ValueError) as exc:
        _fail(exc)
    if json_out:
        typer.echo(json.dumps(doc, indent=2))
        return
    for name, s in doc["strategies"].items():
        ci = s["success_rate_ci95"]
        typer.echo(
            f"{name:12s} success {s['success_rate']:.3f} [{ci[0]:.3f}, {ci[1]:.3f}] (Wilson)  "
            f"peak {s['peak_force_max']:.1f} N  over-force trials {s['safety_violations']}  "
            f"safety stops {s.get('safety_stops', 0)}"
        )
    typer.echo(f"wrote {doc['run_dir']}")


@app.command()
def mpcc(
    model: list[str] = typer.Option(
        None,
        "--model",
        help="Aligner directory from train_mpcc_aligner (repeatable: one row each).",
    ),
    trials: int = typer.Option(200, "--trials", help="Start states (each run by every strategy)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the start states and randomisation."),
    no_baseline: bool = typer.Option(
        False, "--no-baseline", help="Skip the calibration-only (RT18) row."
    ),
    max_attempts: int = typer.Option(10, "--max-attempts", help="Buckling attempts at most."),
    max_force: float = typer.Option(40.0, "--max-force", help="Safety force limit [N]."),
    friction: float = typer.Option(
        None, "--friction", help="Pin/hole friction of the trial scene (default: the dataset's)."
    ),
    carry_state: bool = typer.Option(
        False,
        "--carry-state/--reset-state",
        help="Carry the LSTM state across alignment steps (only for an aligner trained on "
        "alignment sequences; one from `train` is fitted on single steps).",
    ),
    workers: str = typer.Option("auto", "--workers", help=WORKERS_HELP),
    ray_address: str = typer.Option(None, "--ray-address", help=RAY_ADDRESS_HELP),
    out: str = typer.Option("runs", "--out", help="Root folder of run directories."),
    json_out: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
) -> None:
    """MPCC (seed 003): DSNN iterative alignment + spiral buckling + ring turn vs calibration-only."""
    from assemblykit.control.mpcc import MpccTrialConfig, run_mpcc_trials
    from assemblykit.errors import AssemblyKitError

    try:
        workers = resolve_workers(workers)
        cfg = MpccTrialConfig(
            models=list(model or []), trials=trials, seed=seed, calibration_only=not no_baseline,
            max_attempts=max_attempts, max_force_n=max_force, workers=workers, out=out,
            scene={} if friction is None else {"friction": friction}, carry_state=carry_state,
        )  # fmt: skip
        doc = run_mpcc_trials(cfg, ray_address=ray_address, progress=not json_out)
    except (AssemblyKitError, ValueError) as exc:
        _fail(exc)
    if json_out:
        keys = ("success_at", "mean_abs_error_mm", "safety_violations", "safety_stops",
                "safety_violations_definition", "run_dir")  # fmt: skip
        typer.echo(
            json.dumps({k: doc[k] for k in keys} | {"strategies": doc["strategies"]}, indent=2)
        )
        return
    for name, s in doc["strategies"].items():
        at = "  ".join(
            f"≤{k}: {v['rate']:.3f} [{v['ci95'][0]:.3f}, {v['ci95'][1]:.3f}]"
            for k, v in s["success_at"].items()
        )
        e = s["mean_abs_error_mm"] or [float("nan")] * 2
        typer.echo(
            f"{name:40s} {at}  mean |e| {e[0]:.2f}/{e[1]:.2f} mm  "
            f"over-force trials {s['safety_violations']}  safety stops {s['safety_stops']}"
        )
    typer.echo(f"wrote {doc['run_dir']}")


@app.command()
def caec(
    model: list[str] = typer.Option(
        None,
        "--model",
        help="HV-DSSN directory from train_caec_model (repeatable; the first is the proposed one).",
    ),
    trials: int = typer.Option(
        100, "--trials", help="Start states per run (each run by every strategy)."
    ),
    runs: int = typer.Option(
        10, "--runs", help="Runs (success_at mean and std over runs; t-tests)."
    ),
    seed: int = typer.Option(0, "--seed", help="Seed of the start states and randomisation."),
    no_baseline: bool = typer.Option(
        False, "--no-baseline", help="Skip the caec-calibration-only row."
    ),
    max_attempts: int = typer.Option(10, "--max-attempts", help="Buckling iterations at most."),
    max_cycles: int = typer.Option(
        250, "--max-cycles", help="Servo cycles (8 ms) at most before the first press."
    ),
    max_force: float = typer.Option(40.0, "--max-force", help="Safety force limit [N]."),
    time_limit: float = typer.Option(20.0, "--time-limit", help="Twin seconds per trial."),
    workers: str = typer.Option("auto", "--workers", help=WORKERS_HELP),
    ray_address: str = typer.Option(None, "--ray-address", help=RAY_ADDRESS_HELP),
    out: str = typer.Option("runs", "--out", help="Root folder of run directories."),
    json_out: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
) -> None:
    """CAEC (seed 002): 125 Hz 6-DoF servo on HV-DSSN predictions + buckling vs calibration-only."""
    from assemblykit.control.caec import CaecTrialConfig, run_caec_trials
    from assemblykit.errors import AssemblyKitError

    try:
        workers = resolve_workers(workers)
        cfg = CaecTrialConfig(
            models=list(model or []), trials=trials, runs=runs, seed=seed,
            calibration_only=not no_baseline, max_attempts=max_attempts, max_cycles=max_cycles,
            max_force_n=max_force, time_limit_s=time_limit, workers=workers, out=out,
        )  # fmt: skip
        doc = run_caec_trials(cfg, ray_address=ray_address, progress=not json_out)
    except (AssemblyKitError, ValueError) as exc:
        _fail(exc)
    if json_out:
        keys = (
            "success_at",
            "p_values",
            "safety_violations",
            "safety_stops",
            "safety_violations_definition",
            "mean_abs_error",
            "proposed",
            "run_dir",
        )
        typer.echo(
            json.dumps({k: doc[k] for k in keys} | {"strategies": doc["strategies"]}, indent=2)
        )
        return
    for name, s in doc["strategies"].items():
        at = "  ".join(
            f"≤{k}: {v['mean']:.3f}±{(v['std'] if v['std'] is not None else float('nan')):.3f}"
            for k, v in s["success_at"].items()
        )
        typer.echo(
            f"{name:40s} {at}  over-force trials {s['safety_violations']}  "
            f"safety stops {s['safety_stops']}"
        )
    for base, tests in doc["p_values"].items():
        ps = "  ".join(f"≤{k}: p={v['p_value']}" for k, v in tests.items())
        typer.echo(f"  {doc['proposed']} vs {base}: {ps}")
    typer.echo(f"wrote {doc['run_dir']}")

"""``assemblykit tune``: hyper-parameter search (seed 001 §4.3) with Optuna / Ray Tune.

Mount either the function (``app.command("tune")(tune)``) or the one-command sub-app
(``app.add_typer(_tune_cli.app, name="tune")``); both give ``assemblykit tune --dataset ...``.
"""

from __future__ import annotations

import typer

from assemblykit._cli_help import RAY_ADDRESS_HELP, WORKERS_HELP, resume_help


def tune(
    dataset: str = typer.Option(..., "--dataset", help="Peg dataset (.h5 from `simulate peg` or `simulate peg-slide`)."),
    model: str = typer.Option(
        "dnn-regression", "--model", help="dnn-regression | dnn-classifier | cnn1d."
    ),
    trials: int = typer.Option(10, "--trials", help="Trials (seed 001: 10)."),
    epochs: int = typer.Option(30, "--epochs", help="Epochs per trial (seed 001: 30)."),
    sampler: str = typer.Option("random", "--sampler", help="random | tpe."),
    inputs: str = typer.Option(
        "all", "--inputs", help="all | tcp_ft | joint_torques | groups joined by '+'."
    ),
    window: int = typer.Option(10, "--window", help="Samples per input window (10 = 20 ms)."),
    per_episode: int = typer.Option(
        10, "--per-episode",
        help="Windows cut from each sample (1 for `simulate peg-slide`, whose samples are windows).",
    ),  # fmt: skip
    seed: int = typer.Option(0, "--seed"),
    device: str = typer.Option("auto", "--device", help="auto | cpu | cuda."),
    workers: str = typer.Option("auto", "--workers", help=WORKERS_HELP),
    ray_address: str = typer.Option(
        None,
        "--ray-address",
        help=RAY_ADDRESS_HELP + " Same results as local.",
    ),
    out: str = typer.Option("runs", "--out", help="Root folder of run directories."),
    resume: str = typer.Option(
        None,
        "--resume",
        metavar="RUN_DIR",
        help=resume_help("trials"),
    ),
    json_out: bool = typer.Option(False, "--json", help="Print the result document as JSON."),
) -> None:
    """Search hidden layers / units / activation / learning rate; save trials and the best.

    Ctrl-C / SIGTERM stops after the trial in progress (exit code 130 / 143); run the
    same command again to resume: finished trials are not refitted and the results equal
    an uninterrupted run's.
    """
    from pathlib import Path

    from assemblykit.errors import AssemblyKitError, ConfigError
    from assemblykit.sim.record import resolve_workers
    from assemblykit.tasks.tune import TuneConfig, run_tune, tune_json

    try:
        cfg = TuneConfig(
            dataset=dataset, model=model, trials=trials, epochs=epochs, sampler=sampler,
            inputs=inputs, window=window, per_episode=per_episode, seed=seed, device=device,
            out=out,
        )  # fmt: skip
        if resume is not None and not Path(resume).is_dir():
            raise ConfigError(f"--resume {resume}: no such run directory")
        try:
            n_workers = resolve_workers(workers)
        except ConfigError as exc:
            raise ConfigError(f"--workers: {exc}") from None
        where = f"Ray cluster {ray_address}" if ray_address else f"{n_workers} worker(s)"
        typer.echo(f"tune: {trials} trials of {model} on {where}", err=True)
        doc = run_tune(
            cfg, ray_address=ray_address, workers=n_workers, progress=not json_out,
            run_dir=resume,
        )  # fmt: skip
    except (AssemblyKitError, ValueError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    if json_out:
        typer.echo(tune_json(doc))
        return
    b = doc["best"]
    typer.echo(f"best {b['spec']}: {b['objective']} {b['value']:.4g}; test {b['test']}")
    typer.echo(
        f"wrote {doc['run_dir']} (predictor: assemblykit assemble peg --model {doc['run_dir']})"
    )


app = typer.Typer(help="Hyper-parameter search (seed 001 §4.3).", invoke_without_command=True)
app.callback()(tune)

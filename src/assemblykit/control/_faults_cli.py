"""``assemblykit faults``: strategies on the twin under injected faults (degradation curves)."""

from __future__ import annotations

import json

import typer

from assemblykit._cli_help import resume_help
from assemblykit.sim.record import WORKERS_HELP


def faults(
    strategy: str = typer.Option(
        ...,
        "--strategy",
        help="search-and-hop | search-and-insert | spiral | straight-descent (peg twin), "
        "iterative-alignment | calibration-only (mpcc twin), btb-mating | btb-blind (BtB "
        "connector twin), caec-servo | caec-calibration-only (CAEC visuo-tactile twin).",
    ),
    model: str = typer.Option(
        None,
        "--model",
        help="Predictor (peg, btb-mating), aligner (mpcc) or train_caec_model (caec) run "
        "directory.",
    ),
    trials: int = typer.Option(100, "--trials", help="Trials per fault and level."),
    fault: list[str] = typer.Option(
        None, "--fault", help="Faults to inject (repeatable; default: every one that applies)."
    ),
    levels: str = typer.Option(
        "0,0.5,1", "--levels", help="Fault levels in [0, 1], comma separated."
    ),
    seed: int = typer.Option(0, "--seed"),
    error_mm: float = typer.Option(
        None,
        "--error-mm",
        help="Start errors uniform in ±this per axis [mm] (default: peg 20; btb ±1.5 x "
        "half-tolerance; not for caec, whose starts are the collection's disturbance).",
    ),
    time_limit: float = typer.Option(
        None,
        "--time-limit",
        help="Seconds per trial (default 15 peg, 60 mpcc, 2.5 btb-mating, 0.5 btb-blind, "
        "20 caec).",
    ),
    workers: str = typer.Option("auto", "--workers", help=WORKERS_HELP),
    out: str = typer.Option("runs", "--out", help="Root folder of run directories."),
    json_out: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
    resume: str = typer.Option(
        None,
        "--resume",
        metavar="RUN_DIR",
        help=resume_help("trials"),
    ),
) -> None:
    """Inject faults (sensor dropout, stuck, spikes, drift, camera, calibration, lag, bad model)
    and report per fault and level: trials, success rate, true-limit violations, safe stops.

    SIGINT/SIGTERM stops after the running trials and keeps every finished one (exit code
    130/143); rerunning the same command resumes and ends with the same results."""
    from assemblykit.control.faults import FAULTS, run_faults
    from assemblykit.errors import AssemblyKitError
    from assemblykit.sim.record import resolve_workers

    try:
        workers = resolve_workers(workers)
        try:
            lv = tuple(float(v) for v in levels.split(",") if v.strip())
        except ValueError:
            raise AssemblyKitError(f"--levels must be numbers in [0, 1] joined by commas, got {levels!r}") from None  # fmt: skip
        doc = run_faults(
            strategy, model=model or "", faults=list(fault) if fault else None, levels=lv,
            trials=trials, seed=seed, error_mm=error_mm, time_limit_s=time_limit,
            workers=workers, out=out, progress=not json_out, run_dir=resume,
        )  # fmt: skip
    except (AssemblyKitError, ValueError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    if json_out:
        typer.echo(json.dumps(doc, indent=2))
        return
    typer.echo(f"{strategy}: {trials} trials per point; faults known: {', '.join(sorted(FAULTS))}")
    for name, cells in doc["results"].items():
        for key, c in cells.items():
            ci = c["success_rate_ci95"] or [float("nan")] * 2
            typer.echo(
                f"{name:18s} level {key:>4s}  success {c['success_rate']:.2f} [{ci[0]:.2f}, {ci[1]:.2f}]  "
                f"violations {c['safety_violations']}  safe stops {c['safe_stops']} {c['safe_stops_by_kind']}"
            )
    typer.echo(f"wrote {doc['run_dir']}")

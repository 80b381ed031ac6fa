"""``assemblykit teach ...``: record demonstrations, bench the protocols, replay, export."""

from __future__ import annotations

import json

import typer

app = typer.Typer(
    name="teach",
    help="Teaching-based arm (seed 004): demonstrations, pattern recognition, replay.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _fail(exc: Exception) -> None:
    typer.echo(f"error: {exc}", err=True)
    raise typer.Exit(2)


@app.command()
def record(
    pattern: list[str] = typer.Option(
        ["rectangle", "triangle", "circle"],
        "--pattern",
        help="rectangle | triangle | circle (repeatable).",
    ),
    n: int = typer.Option(15, "--n", help="Demonstrations per pattern."),
    out: str = typer.Option(..., "--out", help="Folder for the CSV files."),
    seed: int = typer.Option(0, "--seed", help="Random seed of the simulated operator."),
    config: str = typer.Option(None, "--config", help="TOML TeachConfig; flags given override it."),
    json_out: bool = typer.Option(False, "--json", help="Print the written files as JSON."),
) -> None:
    """Simulate teaching-mode demonstrations in the twin; write raw and trimmed CSVs at 100 Hz."""
    from assemblykit.errors import AssemblyKitError
    from assemblykit.teach.demonstrations import TeachConfig, record_demonstrations

    try:
        base = TeachConfig.from_toml(config).to_dict() if config else {}
        base.update(patterns=list(pattern), n_per_class=n, seed=seed)
        cfg = TeachConfig.from_dict(base)
        files = record_demonstrations(cfg, out, progress=not json_out)
    except (AssemblyKitError, ValueError) as exc:
        _fail(exc)
    if json_out:
        typer.echo(json.dumps({"out": out, "files": [str(f) for f in files]}, indent=2))
    else:
        typer.echo(f"wrote {len(files)} demonstrations (+ *_raw.csv) to {out}")


@app.command()
def bench(
    data: str = typer.Option(..., "--data", help="Folder of demonstration CSVs."),
    model: list[str] = typer.Option(
        None, "--model", help="name or name:key=value,... (repeatable; default: seed 004's set)."
    ),
    seeds: int = typer.Option(5, "--seeds", help="Repetitions (seeds 0..N-1)."),
    protocol: list[str] = typer.Option(
        None, "--protocol", help="seed | group (repeatable; default both)."
    ),
    preset: str = typer.Option(
        None, "--preset", help="seed (15 per class) | large (50 per class)."
    ),
    n_per_class: int = typer.Option(
        None, "--n-per-class", help="Record this many first if --data is empty."
    ),
    length: int = typer.Option(None, "--length", help="Fixed series length (default 500)."),
    quick: bool = typer.Option(False, "--quick", help="Shrink epochs for CPU demos."),
    device: str = typer.Option("auto", "--device", help="auto | cpu | cuda."),
    out: str = typer.Option("runs", "--out", help="Root folder of run directories."),
    json_out: bool = typer.Option(False, "--json", help="Print the result document as JSON."),
    config: str = typer.Option(
        None, "--config", help="TOML TeachBenchConfig; flags given override it."
    ),
) -> None:
    """Seed 004's protocol (augment, then split) beside a group-aware one (split, then augment)."""
    from assemblykit.errors import AssemblyKitError, ConfigError
    from assemblykit.teach.protocol import PRESETS, TeachBenchConfig, run_teach_bench

    try:
        base = TeachBenchConfig.from_toml(config).to_dict() if config else {}
        if preset:
            if preset not in PRESETS:
                raise ConfigError(f"--preset must be one of {sorted(PRESETS)}, got {preset!r}")
            base.update(PRESETS[preset])
        base.update(data=data, seeds=seeds, quick=quick, device=device, out=out)
        for key, value in (("models", model), ("protocols", protocol)):
            if value:
                base[key] = list(value)
        if n_per_class is not None:
            base["n_per_class"] = n_per_class
        if length is not None:
            base["length"] = length
        cfg = TeachBenchConfig.from_dict(base)
        doc = run_teach_bench(cfg, progress=not json_out)
    except (AssemblyKitError, ValueError) as exc:
        _fail(exc)
    if json_out:
        typer.echo(json.dumps(doc, indent=2))
        return
    from assemblykit.evaluate._report import fmt

    for s in doc["survival"]:
        typer.echo(
            f"{s['spec']:28s} seed protocol {fmt(s['seed_protocol_accuracy'])}  "
            f"group-aware {fmt(s['group_aware_accuracy'])}  retained {fmt(s['retained'])}"
        )
    typer.echo(f"run directory: {doc['run_dir']}")


@app.command()
def replay(
    demo_csv: str = typer.Argument(..., help="A demonstration CSV (raw or trimmed)."),
    payload: float = typer.Option(0.5, "--payload", help="Payload for the loaded runs (kg)."),
    json_out: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    """Replay a taught trajectory on the twin (joint playback and Cartesian IK tracking),
    without and with a payload; report tracking RMSE (mm) and IAE (mm s)."""
    from assemblykit.errors import AssemblyKitError
    from assemblykit.teach.replay import MODES, replay_report

    try:
        doc = replay_report(demo_csv, payload_kg=payload)
    except (AssemblyKitError, ValueError) as exc:
        _fail(exc)
    if json_out:
        typer.echo(json.dumps(doc, indent=2))
        return
    for mode in MODES:
        for load, r in doc[mode].items():
            typer.echo(
                f"{mode:9s} {load:10s} rmse {r['rmse_mm']:.3f} mm  iae {r['iae']:.3f} mm s  "
                f"max {r['max_error_mm']:.3f} mm"
            )


@app.command()
def export(
    source: str = typer.Argument(..., help="Folder of demonstration CSVs (or one CSV)."),
    out: str = typer.Option(..., "--out", help="New folder for the LeRobot v3.0 dataset."),
) -> None:
    """Export demonstrations to the LeRobot dataset layout (v3.0, parquet + meta)."""
    from assemblykit.errors import AssemblyKitError
    from assemblykit.teach.lerobot import export_lerobot

    try:
        path = export_lerobot(source, out)
    except (AssemblyKitError, ValueError) as exc:
        _fail(exc)
    typer.echo(f"wrote {path}")


@app.command()
def urdf() -> None:
    """Print the path of the shipped teaching-arm URDF."""
    from assemblykit.teach.arm import urdf_path

    typer.echo(str(urdf_path()))

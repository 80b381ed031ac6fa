"""Command line: a thin layer over library functions (``assemblykit --help``).

Each command imports its library lazily, so ``assemblykit --help`` is fast and a command
only pays for what it uses. Sub-command groups that belong to a package (``simulate``,
``ingest``) are defined next to that package in its ``_cli.py`` and added here.
"""

from __future__ import annotations

import typer

from assemblykit._cli_help import resume_help

app = typer.Typer(
    name="assemblykit",
    help="Learning-based robotic assembly: datasets, encodings, models, digital twin, loops.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _add_subapps() -> None:
    # Sub-command groups live beside their packages; their modules import nothing heavy.
    from assemblykit.control._cli import app as assemble_app
    from assemblykit.control._faults_cli import faults
    from assemblykit.ingest._cli import app as ingest_app
    from assemblykit.sim._cli import app as simulate_app
    from assemblykit.tasks._tune_cli import tune
    from assemblykit.teach._cli import app as teach_app

    app.add_typer(simulate_app, name="simulate")
    app.add_typer(ingest_app, name="ingest")
    app.add_typer(assemble_app, name="assemble")
    app.command("faults")(faults)
    app.command("tune")(tune)
    app.add_typer(teach_app, name="teach")


_add_subapps()


def _given(ctx: typer.Context, key: str) -> bool:
    """Whether the option behind BenchConfig field ``key`` was set on the command line
    (compared by name: typer's click and ``import click`` may be different modules)."""
    source = ctx.get_parameter_source({"models": "model"}.get(key, key))
    return getattr(source, "name", None) == "COMMANDLINE"


def _fail(exc: Exception) -> None:
    typer.echo(f"error: {exc}", err=True)
    raise typer.Exit(2)


@app.command()
def datasets(
    json_out: bool = typer.Option(False, "--json", help="Print JSON instead of a table."),
) -> None:
    """List the datasets available offline (shipped archives) with their sizes."""
    from assemblykit.data._loaders import list_datasets

    items = list_datasets()
    if json_out:
        import json

        typer.echo(json.dumps(items, indent=2))
        return
    from rich.console import Console
    from rich.table import Table

    table = Table(title="datasets available offline")
    cols = [
        "name",
        "source",
        "task",
        "n_train",
        "n_test",
        "n_channels",
        "min_length",
        "max_length",
        "n_classes",
    ]
    for c in cols:
        table.add_column(c, no_wrap=True)
    for it in items:
        table.add_row(*["" if it.get(c) is None else str(it.get(c)) for c in cols])
    # never squeeze names to fit a narrow or absent terminal: a listing is read in full
    Console(width=max(Console().width, 130)).print(table)


@app.command()
def encode(
    dataset: str = typer.Option(..., "--dataset", help="Archive name or dataset path."),
    encoding: list[str] = typer.Option(
        ["rp"], "--encoding", help="rp, gasf, gadf, mtf (repeatable)."
    ),
    out: str = typer.Option(..., "--out", help="PNG file to write."),
    n_per_class: int = typer.Option(1, "--per-class", help="Examples per class."),
) -> None:
    """Draw an encoding gallery: example series and their encodings, one row per class."""
    from assemblykit.data._loaders import load
    from assemblykit.encode.gallery import draw_gallery
    from assemblykit.errors import AssemblyKitError

    try:
        ds = load(dataset)
        if ds.y is None:
            raise ValueError(f"dataset {dataset!r} has no class labels to draw rows by")
        path = draw_gallery(
            ds.X, ds.y, ds.class_names, list(encoding), out, n_per_class=n_per_class, title=dataset
        )
    except (AssemblyKitError, ValueError) as exc:
        _fail(exc)
    typer.echo(f"wrote {path}")


@app.command()
def bench(
    ctx: typer.Context,
    dataset: str = typer.Option(
        None,
        "--dataset",
        help="Archive name (see `datasets`) or .h5/.csv path (required without --config).",
    ),
    model: list[str] = typer.Option(
        None,
        "--model",
        help="name or name:key=value,... (repeatable; required without --config).",
    ),
    split: str = typer.Option(
        "archive", "--split", help="archive | stratified | group | random (regressors)."
    ),
    seeds: int = typer.Option(3, "--seeds", help="Repetitions (seeds 0..N-1)."),
    test_size: float = typer.Option(0.25, "--test-size", help="Test fraction for drawn splits."),
    quick: bool = typer.Option(False, "--quick/--no-quick", help="Shrink epochs for CPU demos."),
    device: str = typer.Option("auto", "--device", help="auto | cpu | cuda."),
    znormalise: bool = typer.Option(False, "--znormalise/--no-znormalise", help="Z-normalise each series."),
    out: str = typer.Option("runs", "--out", help="Root folder of run directories."),
    json_out: bool = typer.Option(False, "--json", help="Print the result document as JSON."),
    config: str = typer.Option(None, "--config", help="TOML BenchConfig; flags given override it."),
    protocol: str = typer.Option(
        "standard",
        "--protocol",
        help="standard | teach (seed 004, a `teach record` folder) | peg-ablation | peg-generalisation (seed 001).",
    ),
    moved: list[str] = typer.Option(
        None, "--moved", help="peg-generalisation: a collection with the hole moved (repeatable)."
    ),
    sequences: bool = typer.Option(
        False,
        "--sequences/--no-sequences",
        help="Regressors: samples sharing Dataset.groups are one sequence (sequence_ids).",
    ),
    resume: str = typer.Option(
        None,
        "--resume",
        metavar="RUN_DIR",
        help=resume_help("fits"),
    ),
    reuse: list[str] = typer.Option(
        None,
        "--reuse",
        metavar="RUN_DIR",
        help="Copy the fits of another bench run (same data, split and settings; "
        "the same spec and seed) instead of refitting them (repeatable).",
    ),
    workers: str = typer.Option(
        "1",
        "--workers",
        help="(model, seed) fits run at once in worker processes, each on CPUs // N torch "
        "threads ('auto': one per CPU); 1 fits in this process. Scores depend on torch's "
        "thread count, not on the process.",
    ),
) -> None:
    """Fit and score models on one dataset over repeated seeds; write a run directory.

    Classifiers are scored on the labels (accuracy, F1, ...); when every model is a
    regressor, on the targets: max / min / mean absolute error per axis (mm where the
    dataset states a scale), parameter count and response time (seed 003 Tables 1-2).
    """
    from assemblykit.errors import AssemblyKitError
    from assemblykit.tasks.bench import BenchConfig, bench_json, run_bench

    flags = dict(
        dataset=dataset, models=list(model or []), split=split, seeds=seeds,
        test_size=test_size, quick=quick, device=device, znormalise=znormalise, out=out,
        protocol=protocol, moved=list(moved or []), sequences=sequences,
    )  # fmt: skip
    try:
        if config:
            # the file's values, then every flag given on the command line
            base = BenchConfig.from_toml(config).to_dict()
            base.update({k: v for k, v in flags.items() if _given(ctx, k)})
            cfg = BenchConfig.from_dict(base)
        else:
            if not dataset or not model:
                raise ValueError("bench needs --dataset and --model (or a --config file)")
            cfg = BenchConfig(**flags)
        doc = run_bench(
            cfg, progress=not json_out, run_dir=resume, workers=workers, reuse=list(reuse or [])
        )
    except (AssemblyKitError, ValueError) as exc:
        _fail(exc)
    if json_out:
        typer.echo(bench_json(doc))
    elif "survival" in doc:  # the teach protocol
        from assemblykit.evaluate._report import fmt

        for r in doc["survival"]:
            typer.echo(
                f"{r['spec']:40s} seed protocol {fmt(r['seed_protocol_accuracy'])} "
                f"group-aware {fmt(r['group_aware_accuracy'])} retained {fmt(r['retained'])}"
            )
        typer.echo(f"run directory: {doc['run_dir']}")
    elif "rows" in doc:  # a peg protocol
        from assemblykit.evaluate._report import fmt

        for r in doc["rows"]:
            m = r["metric"]
            typer.echo(f"{r['label']:70s} {m} {fmt(r[m])} CI {fmt(r[m + '_ci95'])}")
        typer.echo(f"run directory: {doc['run_dir']}")
    elif doc.get("task") == "regression":
        from assemblykit.evaluate._report import fmt

        sfx = f"_{doc['physical_unit']}" if doc["physical_unit"] else ""
        unit = doc["physical_unit"] or "/".join(doc["target_units"]) or "target units"
        for m in doc["models"]:
            errs = ", ".join(f"{a} {fmt(m[f'mae_{a}{sfx}'])}" for a in doc["axes"])
            typer.echo(
                f"{m['spec']:40s} MAE [{unit}] {errs}; response {fmt(m['response_ms'], 2)} ms"
            )
        typer.echo(f"run directory: {doc['run_dir']}")
    else:
        from assemblykit.evaluate._report import fmt

        for m in doc["models"]:
            typer.echo(
                f"{m['spec']:40s} test acc {fmt(m['test_accuracy'])} CI {fmt(m['test_accuracy_ci95'])}"
            )
        typer.echo(f"run directory: {doc['run_dir']}")


@app.command()
def train(
    dataset: str = typer.Option(..., "--dataset", help="Archive name or dataset path."),
    model: str = typer.Option(..., "--model", help="Model SPEC: name or name:key=value,..."),
    out: str = typer.Option(..., "--out", help="Directory to save the fitted model in."),
    seed: int = typer.Option(0, "--seed", help="random_state of the model."),
    quick: bool = typer.Option(False, "--quick", help="Shrink epochs for CPU demos."),
    device: str = typer.Option("auto", "--device", help="auto | cpu | cuda."),
) -> None:
    """Fit one model (on the official training part if there is one) and save it (no pickle)."""
    import json

    from assemblykit.errors import AssemblyKitError
    from assemblykit.tasks.train import train_model

    try:
        from assemblykit.registry import MODELS, parse_spec

        tags = MODELS.get(parse_spec(model)[0]).tags
        if tags.get("family") == "hvdssn":
            # seed 002's visuo-tactile network: its directory drives `assemble caec --model`
            from assemblykit.control.caec import train_caec_model

            summary = train_caec_model(dataset, model, out, quick=quick, seed=seed, device=device)
        elif tags.get("input") == "images":
            # an image aligner (seed 003): its directory drives `assemble mpcc --model`
            from assemblykit.control.mpcc import train_mpcc_aligner

            summary = train_mpcc_aligner(dataset, model, out, quick=quick, seed=seed, device=device)
        else:
            summary = train_model(dataset, model, out, seed=seed, quick=quick, device=device)
    except (AssemblyKitError, ValueError) as exc:
        _fail(exc)
    typer.echo(json.dumps(summary, indent=2))


@app.command()
def predict(
    model_dir: str = typer.Argument(..., help="A directory written by `assemblykit train`."),
    dataset: str = typer.Option(..., "--dataset", help="Archive name or dataset path."),
    json_out: bool = typer.Option(False, "--json", help="Print predictions as JSON."),
) -> None:
    """Load a saved model and predict a dataset's test part (or every sample)."""
    import json

    from assemblykit.errors import AssemblyKitError
    from assemblykit.tasks.train import predict_model

    try:
        res = predict_model(model_dir, dataset)
    except (AssemblyKitError, ValueError) as exc:
        _fail(exc)
    if json_out:
        typer.echo(json.dumps(res))
    else:
        acc = f", accuracy {res['accuracy']:.4f}" if "accuracy" in res else ""
        typer.echo(f"{res['n']} predictions{acc}")


@app.command("export")
def export_model(
    run_dir: str = typer.Argument(
        ..., help="A directory written by `assemblykit train`, or a predictor directory."
    ),
    onnx: bool = typer.Option(False, "--onnx", help="Export to ONNX (the only format so far)."),
    opset: int = typer.Option(18, "--opset", help="ONNX opset (>= 17; resized images need 18)."),
    json_out: bool = typer.Option(False, "--json", help="Print the export record as JSON."),
) -> None:
    """Export a saved network, input normalisation and encoding included (model.onnx)."""
    import json

    from assemblykit.errors import AssemblyKitError, ConfigError

    try:
        if not onnx:
            raise ConfigError("choose an export format: --onnx")
        from assemblykit.models._export import export_run_dir

        info = export_run_dir(run_dir, opset=opset)
    except (AssemblyKitError, ValueError) as exc:
        _fail(exc)
    if json_out:
        typer.echo(json.dumps(info, indent=2))
        return
    parity = info["parity"]
    shapes = ", ".join(f"{i['name']} {i['shape']} {i['dtype']}" for i in info["inputs"])
    typer.echo(f"wrote {info['path']} (opset {info['opset']}; inputs {shapes})")
    typer.echo(
        f"parity vs torch: {parity['metric']} {parity['error']:.3g} (<= {parity['tolerance']:g})"
    )

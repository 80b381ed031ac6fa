"""``assemblykit ingest ...``: sensor logs into Datasets (one function per format)."""

from __future__ import annotations

from pathlib import Path

import typer

app = typer.Typer(help="Read sensor logs and streams into HDF5 datasets.", no_args_is_help=True)


@app.command("dynpick")
def dynpick(
    log: Path = typer.Argument(..., help="Raw DynPick log (frames 'N Fx Fy Fz Mx My Mz CRLF')."),
    out: Path = typer.Option(..., "--out", help="HDF5 dataset to write."),
    sample_rate: float | None = typer.Option(None, "--sample-rate", help="Sensor rate [Hz]."),
    zero: str | None = typer.Option(
        None, "--zero", help="Zero points [LSB]: one or six, comma-separated."
    ),
    sensitivity: str | None = typer.Option(
        None, "--sensitivity", help="Six sensitivities LSB/N, LSB/(N·m), comma-separated."
    ),
    channels: str = typer.Option("Fx,Fy,Fz,Mx,My,Mz", "--channels", help="Channels to keep."),
    window: int | None = typer.Option(
        None, "--window", help="Cut into windows of this many samples."
    ),
) -> None:
    """Convert a DynPick log with Eq. 1 of seed 000 and write it as a Dataset."""
    from assemblykit.ingest.dynpick import (
        DynPickCalibration,
        parse_sensitivity,
        read_dynpick,
        to_dataset,
    )

    kw = {}
    if zero is not None:
        try:
            z = [float(v) for v in zero.split(",")]
        except ValueError:
            raise typer.BadParameter(
                f"--zero {zero!r}: expected numbers separated by commas"
            ) from None
        kw["zero"] = z[0] if len(z) == 1 else tuple(z)
    if sensitivity is not None:
        kw["sensitivity"] = parse_sensitivity(sensitivity)
    rec = read_dynpick(log, DynPickCalibration(**kw))
    ds = to_dataset(
        rec,
        sample_rate=sample_rate,
        channels=tuple(c.strip() for c in channels.split(",") if c.strip()),
        window=window,
    )
    ds.save(out)
    s = rec.summary()
    typer.echo(
        f"{log}: {s['frames']} frames, {s['corrupt']} corrupt, {s['truncated']} truncated, "
        f"{s['dropped']} dropped -> {out} ({len(ds)} x {ds.n_channels} x {ds.length})"
    )

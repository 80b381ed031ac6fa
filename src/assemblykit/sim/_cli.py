"""``assemblykit simulate ...``: run a twin scene's data collection (one function per scene)."""

from __future__ import annotations

from pathlib import Path

import typer

from assemblykit._cli_help import AUTO_WORKERS, RAY_ADDRESS_HELP, WORKERS_HELP

app = typer.Typer(help="Run the digital twin's data-collection protocols.", no_args_is_help=True)

AUTO = AUTO_WORKERS


def _workers(workers: str) -> int:
    """``--workers`` resolved (``auto`` -> the usable CPUs); a bad value is a usage error."""
    from assemblykit.errors import ConfigError
    from assemblykit.sim.record import resolve_workers

    try:
        return resolve_workers(workers)
    except ConfigError as exc:
        raise typer.BadParameter(str(exc), param_hint="--workers") from None


def _write_config(config_dict: dict, out: Path) -> Path:
    import tomli_w

    path = out.with_suffix(".config.toml")
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(tomli_w.dumps(config_dict).encode())
    tmp.replace(path)
    return path


def _where(workers: int, ray_address: str | None) -> str:
    return f"Ray cluster {ray_address}" if ray_address is not None else f"{workers} worker(s)"


def _samples_already_recorded(out: Path) -> int:
    """Samples in a finished or partial file at ``out`` (a resumed run skips them)."""
    from assemblykit.data import load_dataset

    for p in (out.with_name(out.name + ".partial"), out):
        if p.exists():
            return len(load_dataset(p))
    return 0


def _class_figures(ds, out: Path) -> list[Path]:
    """One PNG per class: every force trace (thin) and the class mean (thick)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    paths = []
    t = (
        np.arange(1, ds.length + 1) / ds.sample_rate * 1e3
        if ds.sample_rate
        else np.arange(ds.length)
    )
    for c, name in enumerate(ds.class_names):
        sel = ds.y == c
        if not sel.any():
            continue
        fig, ax = plt.subplots(figsize=(5, 3.2), dpi=120)
        ax.plot(t, ds.X[sel, 0].T, color="0.7", lw=0.6)
        ax.plot(t, ds.X[sel, 0].mean(axis=0), color="C0", lw=2, label=f"mean of {int(sel.sum())}")
        ax.set_xlabel("time from push start [ms]" if ds.sample_rate else "sample")
        ax.set_ylabel(f"{ds.channel_names[0]} [{ds.channel_units[0]}]")
        ax.set_title(f"{out.stem}: {name}")
        ax.legend(loc="upper left")
        fig.tight_layout()
        path = out.with_name(f"{out.stem}_{name}.png")
        fig.savefig(path)
        plt.close(fig)
        paths.append(path)
    return paths


def _resolve_config(cls, quick: bool, config: Path | None, seed: int | None):
    """The scene config: quick or default values, then the TOML file, then --seed."""
    import tomllib

    from assemblykit.errors import ConfigError

    d: dict = cls.quick().to_dict() if quick else {}
    if config is not None:
        try:
            d.update(tomllib.loads(config.read_text()))
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise typer.BadParameter(f"{config}: {exc}") from None
    if seed is not None:
        d["seed"] = seed
    try:
        return cls.from_dict(d)
    except ConfigError as exc:
        raise typer.BadParameter(str(exc)) from None


@app.command("btb")
def btb(
    out: Path = typer.Option(..., "--out", help="HDF5 dataset to write (resumable)."),
    quick: bool = typer.Option(
        False, "--quick", help="Small run: 0.04 mm grid, one push per point."
    ),
    workers: str = typer.Option(AUTO, "--workers", help=WORKERS_HELP),
    ray_address: str | None = typer.Option(None, "--ray-address", help=RAY_ADDRESS_HELP),
    seed: int | None = typer.Option(None, "--seed", help="Seed of every random draw (default 0)."),
    config: Path | None = typer.Option(None, "--config", help="TOML file with BtbConfig fields."),
    progress: bool = typer.Option(True, "--progress/--no-progress"),
) -> None:
    """Board-to-board connector mating (seed 000): Fz series over the tolerance grid."""
    import time

    from assemblykit.sim.btb import BtbConfig, episode_params, simulate_btb

    cfg = _resolve_config(BtbConfig, quick, config, seed)
    workers = _workers(workers)
    n = len(episode_params(cfg)[0])
    typer.echo(
        f"btb: {n} pushes, {cfg.episode_duration_s * 1e3:.0f} ms simulated each, "
        f"{_where(workers, ray_address)} -> {out}"
    )
    before = _samples_already_recorded(out)
    t0 = time.perf_counter()
    ds = simulate_btb(cfg, out, workers=workers, ray_address=ray_address, progress=progress)
    wall = time.perf_counter() - t0
    sim_s = (len(ds) - before) * cfg.episode_duration_s  # one sample per push
    cfg_path = _write_config(cfg.to_dict(), out)
    figs = _class_figures(ds, out)
    typer.echo(
        f"btb: {len(ds)} series of {ds.length} in {wall:.1f} s wall; "
        f"{sim_s / wall:.3f} simulated s per wall s ({len(ds) - before} pushes simulated now, "
        f"{_where(workers, ray_address)})"
    )
    typer.echo(f"btb: class counts {ds.describe().get('class_counts')}; config {cfg_path}")
    for p in figs:
        typer.echo(f"btb: figure {p}")


@app.command("peg")
def peg(
    out: Path = typer.Option(..., "--out", help="HDF5 dataset of hold windows (traces beside it)."),
    quick: bool = typer.Option(
        False, "--quick", help="Small run: 5 x 5 positions 10 mm apart, 2 mm/s, 500 ms hold."
    ),
    workers: str = typer.Option(AUTO, "--workers", help=WORKERS_HELP),
    ray_address: str | None = typer.Option(None, "--ray-address", help=RAY_ADDRESS_HELP),
    seed: int | None = typer.Option(None, "--seed", help="Seed of every random draw (default 0)."),
    config: Path | None = typer.Option(None, "--config", help="TOML file with PegConfig fields."),
    progress: bool = typer.Option(True, "--progress/--no-progress"),
) -> None:
    """Peg-in-hole on a 7-DoF arm (seed 001 §4.2): 121 error positions, F/T + joint torques."""
    from assemblykit.data import load_dataset
    from assemblykit.sim.peg import PegConfig, plot_peg_traces, simulate_peg, traces_path

    cfg = _resolve_config(PegConfig, quick, config, seed)
    workers = _workers(workers)
    n = len(cfg.grid()) * cfg.repeats
    typer.echo(
        f"peg: {n} episodes, physics step {cfg.timestep * 1e3:g} ms, "
        f"{_where(workers, ray_address)} -> {out}"
    )
    ds = simulate_peg(
        cfg, out, workers=workers, ray_address=ray_address, progress=progress, verbose=False
    )
    cfg_path = _write_config(cfg.to_dict(), out)
    fig = plot_peg_traces(load_dataset(traces_path(out)), out.with_suffix(".png"))
    m = ds.meta
    typer.echo(
        f"peg: {len(ds)} samples {tuple(ds.X.shape[1:])} in {m['wall_seconds']:.1f} s wall; "
        f"{m['realtime_factor']:.1f} simulated s per wall s ({m['sim_seconds']:.0f} s simulated "
        f"in this run, {_where(workers, ray_address)})"
    )
    typer.echo(f"peg: class counts {ds.describe().get('class_counts')}; config {cfg_path}")
    typer.echo(f"peg: traces {traces_path(out)}; figure {fig}")


@app.command("peg-slide")
def peg_slide(
    out: Path = typer.Option(..., "--out", help="HDF5 dataset of sliding windows."),
    quick: bool = typer.Option(False, "--quick", help="Small run: 12 trials of at most 4 s."),
    workers: str = typer.Option(AUTO, "--workers", help=WORKERS_HELP),
    ray_address: str | None = typer.Option(None, "--ray-address", help=RAY_ADDRESS_HELP),
    seed: int | None = typer.Option(None, "--seed", help="Seed of every random draw (default 0)."),
    config: Path | None = typer.Option(None, "--config", help="TOML file with SlideConfig fields."),
    progress: bool = typer.Option(True, "--progress/--no-progress"),
) -> None:
    """Peg windows recorded while search-and-insert slides the pressed peg (our addition to
    seed 001: the model is asked while sliding, the paper's collection holds still)."""
    import numpy as np

    from assemblykit.control.slide import SlideConfig, simulate_peg_slide

    cfg = _resolve_config(SlideConfig, quick, config, seed)
    workers = _workers(workers)
    typer.echo(
        f"peg-slide: {cfg.trials} slides from starts within +-{cfg.error_mm:g} mm, "
        f"{_where(workers, ray_address)} -> {out}"
    )
    ds = simulate_peg_slide(
        cfg, out, workers=workers, ray_address=ray_address, progress=progress
    )
    cfg_path = _write_config(cfg.to_dict(), out)
    err = np.hypot(ds.targets[:, 0], ds.targets[:, 1]) if len(ds) else np.zeros(0)
    typer.echo(
        f"peg-slide: {len(ds)} windows {tuple(ds.X.shape[1:])} from {cfg.trials} slides; "
        f"|error| median {np.median(err) if len(err) else float('nan'):.2f} mm; config {cfg_path}"
    )


@app.command("mpcc")
def mpcc(
    out: Path = typer.Option(
        ..., "--out", help="HDF5 dataset of image pairs to write (resumable)."
    ),
    quick: bool = typer.Option(
        False, "--quick", help="Small run: 4 episodes x 5 deviation pairs at 96 x 96."
    ),
    workers: str = typer.Option(AUTO, "--workers", help=WORKERS_HELP),
    ray_address: str | None = typer.Option(None, "--ray-address", help=RAY_ADDRESS_HELP),
    seed: int | None = typer.Option(None, "--seed", help="Seed of every random draw (default 0)."),
    config: Path | None = typer.Option(None, "--config", help="TOML file with MpccConfig fields."),
    progress: bool = typer.Option(True, "--progress/--no-progress"),
) -> None:
    """Multi-pin circular connector (seed 003 §4.3.1): reference / deviation image pairs."""
    from assemblykit.sim.mpcc import MpccConfig, plot_mpcc_samples, simulate_mpcc

    cfg = _resolve_config(MpccConfig, quick, config, seed)
    workers = _workers(workers)
    typer.echo(
        f"mpcc: {cfg.n_samples} samples ({cfg.n_episodes} episodes x {cfg.samples_per_episode}), "
        f"{cfg.connector} connector, {cfg.height}x{cfg.width} images, "
        f"{_where(workers, ray_address)} -> {out}"
    )
    ds = simulate_mpcc(
        cfg, out, workers=workers, ray_address=ray_address, progress=progress, verbose=False
    )
    cfg_path = _write_config(cfg.to_dict(), out)
    fig = plot_mpcc_samples(ds, out.with_suffix(".png"))
    m = ds.meta
    typer.echo(
        f"mpcc: {len(ds)} samples, images {tuple(ds.images.shape[1:])} in {m['wall_seconds']:.1f} s "
        f"wall; {m['frames_per_second']:.1f} frames/s ({m['frames_rendered']} rendered now, "
        f"{_where(workers, ray_address)})"
    )
    typer.echo(f"mpcc: config {cfg_path}; figure {fig}")


@app.command("caec")
def caec(
    out: Path = typer.Option(
        Path("data/caec.h5"), "--out", help="HDF5 dataset of visuo-tactile sequences (resumable)."
    ),
    quick: bool = typer.Option(
        False, "--quick", help="Small run: 4 episodes x 8 samples at 64 x 64."
    ),
    workers: str = typer.Option(AUTO, "--workers", help=WORKERS_HELP),
    seed: int | None = typer.Option(None, "--seed", help="Seed of every random draw (default 0)."),
    config: Path | None = typer.Option(None, "--config", help="TOML file with CaecConfig fields."),
    progress: bool = typer.Option(True, "--progress/--no-progress"),
) -> None:
    """Circular aviation connector with tactile fingers (seed 002 §4.2): 6-DoF sequences."""
    from assemblykit.sim.caec import CaecConfig, plot_caec_samples, simulate_caec

    cfg = _resolve_config(CaecConfig, quick, config, seed)
    workers = _workers(workers)
    typer.echo(
        f"caec: {cfg.n_samples} samples ({cfg.n_episodes} episodes x {cfg.samples_per_episode}), "
        f"{cfg.connector} connector, {cfg.height}x{cfg.width} images, "
        f"{cfg.tactile_window} taxel samples at 125 Hz, {_where(workers, None)} -> {out}"
    )
    ds = simulate_caec(cfg, out, workers=workers, progress=progress)
    cfg_path = _write_config(cfg.to_dict(), out)
    fig = plot_caec_samples(ds, out.with_suffix(".png"))
    m = ds.meta
    typer.echo(
        f"caec: {len(ds)} samples, images {tuple(ds.images.shape[1:])}, X {tuple(ds.X.shape[1:])} "
        f"in {m['wall_seconds']:.1f} s wall; {m['frames_per_second']:.1f} frames/s "
        f"({m['frames_rendered']} rendered now, {_where(workers, None)})"
    )
    typer.echo(
        f"caec: config {cfg_path}; figures {fig}, {fig.with_name(fig.stem + '_tactile.png')}"
    )

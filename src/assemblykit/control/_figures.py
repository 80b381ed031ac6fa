"""Figures, GIF and report of closed-loop trials."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def plot_success_vs_time(rows, strategies, path: Path, time_limit_s: float) -> Path:
    """Cumulative share of trials inserted by time t, per strategy."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4))
    t = np.linspace(0, time_limit_s, 300)
    for s in strategies:
        mine = [r for r in rows if r["strategy"] == s]
        done = np.array([r["seconds"] for r in mine if r["success"]])
        ax.plot(t, [(done <= x).sum() / max(1, len(mine)) for x in t], label=s)
    ax.set_xlabel("time since first contact cycle [s]")
    ax.set_ylabel("share of trials inserted")
    ax.set_ylim(0, 1.02)
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_peak_force(rows, strategies, path: Path, limit: float) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4))
    peaks = [r["peak_force"] for r in rows]
    bins = np.linspace(0, max(max(peaks, default=1.0), limit) * 1.05, 40)
    for s in strategies:
        ax.hist(
            [r["peak_force"] for r in rows if r["strategy"] == s], bins=bins, alpha=0.5, label=s
        )
    ax.axvline(limit, color="k", ls="--", label=f"safety limit {limit:g} N")
    ax.set_xlabel("peak contact force |F| [N]")
    ax.set_ylabel("trials")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_examples(rows, strategies, path_force: Path, path_xy: Path) -> tuple[Path, Path] | None:
    ex = [r for r in rows if r.get("trace")]
    if not ex:
        return None
    plt = _plt()
    trials = sorted({r["trial"] for r in ex})
    fig, axes = plt.subplots(len(trials), 1, figsize=(7, 2.2 * len(trials)), squeeze=False)
    fig2, axes2 = plt.subplots(1, len(trials), figsize=(3.6 * len(trials), 3.6), squeeze=False)
    for i, trial in enumerate(trials):
        ax, ax2 = axes[i, 0], axes2[0, i]
        for j, s in enumerate(strategies):
            r = next((r for r in ex if r["trial"] == trial and r["strategy"] == s), None)
            if r is None:
                continue
            tr = r["trace"]
            ax.plot(tr["t"], tr["fz"], color=f"C{j}", lw=0.8, label=f"{s} ({r['status']})")
            ax2.plot(tr["x"], tr["y"], color=f"C{j}", lw=0.8, label=s)
            ax2.plot(tr["x"][0], tr["y"][0], "o", color=f"C{j}")
        ax.set_ylabel("Fz [N]")
        ax.set_title(f"trial {trial}", fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
        ax2.plot(0, 0, "k+", ms=12)
        ax2.set_aspect("equal")
        ax2.set_title(f"trial {trial}: TCP path [mm]", fontsize=9)
    axes[-1, 0].set_xlabel("time [s]")
    axes2[0, 0].legend(fontsize=7)
    for f, p in ((fig, path_force), (fig2, path_xy)):
        f.tight_layout()
        f.savefig(p, dpi=110)
        plt.close(f)
    return path_force, path_xy


def render_peg_gif(
    scene_d: dict[str, Any], params: dict[str, Any], path: Path, *, every: int = 3
) -> Path | None:
    """Re-run one trial with the report's first strategy and save a GIF of it.

    Frames come from MuJoCo's offscreen renderer in a fresh process, which sets
    ``MUJOCO_GL=egl`` when there is no display before it imports mujoco: an EGL stack
    (Mesa's llvmpipe brings its own LLVM) in the trial process crashed a later torch/triton
    import there. Without a working GL context None is returned and the report says so.
    """
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from assemblykit.control._gl import offscreen_env

    ctx = multiprocessing.get_context("spawn")
    try:
        with offscreen_env(), ProcessPoolExecutor(1, mp_context=ctx) as ex:
            return ex.submit(_render_peg_gif, scene_d, params, str(path), every).result()
    except Exception:  # a renderer process that could not start or crashed (no usable GL)
        return None


def _render_peg_gif(
    scene_d: dict[str, Any], params: dict[str, Any], path: str, every: int
) -> Path | None:
    # torch's triton (an LLVM) must be loaded before the EGL stack (Mesa's llvmpipe, another
    # LLVM): loaded the other way round, the process crashes
    import torch._dynamo  # noqa: F401

    from assemblykit.control.twin_robot import ensure_offscreen_gl

    ensure_offscreen_gl()
    import mujoco
    from PIL import Image

    from assemblykit.control._loop import run_strategy
    from assemblykit.control.safety import SafetyLimits
    from assemblykit.control.trials import _make_strategy
    from assemblykit.control.twin_robot import PegTwinRobot
    from assemblykit.sim.peg import PegConfig

    robot = PegTwinRobot(
        PegConfig.from_dict(scene_d), episode=params["episode"], start_mm=tuple(params["start_mm"]),
        max_seconds=params["time_limit_s"] + 2.0,
    )  # fmt: skip
    try:
        renderer = mujoco.Renderer(robot.model, 240, 320)
    except Exception:  # no GL context (mujoco imported before MUJOCO_GL was set, no EGL)
        return None
    frames: list[Any] = []
    count = [0]

    def grab(rob, obs):
        if count[0] % every == 0:
            frames.append(Image.fromarray(rob.render(renderer)))
        count[0] += 1

    strategy = _make_strategy(
        params["strategy"], params["model"], contact_force_n=params["contact_force_n"],
        search_force_n=params["search_force_n"],
    )  # fmt: skip
    run_strategy(robot, strategy, limits=SafetyLimits(**params["limits"]),
                 time_limit_s=min(params["time_limit_s"], 6.0), on_cycle=grab)  # fmt: skip
    renderer.close()
    if not frames:
        return None
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=int(20 * every), loop=0)
    return Path(path)


def write_trial_report(run: Path, doc: dict[str, Any], rows, cfg, scene_d) -> None:
    from assemblykit.evaluate import Report

    strategies = list(cfg.strategies)
    rep = Report(f"assemble peg: {cfg.trials} trials, seed {cfg.seed}")
    rep.text(
        f"Start errors uniform in ±{cfg.error_mm:g} mm; every strategy runs from the same start "
        f"states and randomisation draws. Time limit {cfg.time_limit_s:g} s; safety limits "
        f"{doc['safety_limits']}. Success-rate CI: Wilson score interval, 95 %."
    )
    s = doc["strategies"]
    rep.table(
        ["strategy", "success rate", "95% CI (Wilson)", "median s", "median cycles",
         "peak |F| max [N]", "peak |F| median [N]", "over-force trials", "safety stops", "p99 cycle latency [ms]"],
        [[k, s[k]["success_rate"], s[k]["success_rate_ci95"], s[k]["median_seconds"], s[k]["median_steps"],
          s[k]["peak_force_max"], s[k]["peak_force_median"], s[k]["safety_violations"], s[k]["safety_stops"],
          s[k]["cycle_latency_p99_ms"]] for k in strategies],
    )  # fmt: skip
    rep.table(
        ["strategy", *s[strategies[0]]["safety_by_kind"].keys()],
        [[k, *s[k]["safety_by_kind"].values()] for k in strategies],
        caption="safety events by kind",
    )
    rep.figure(
        plot_success_vs_time(rows, strategies, run / "success_vs_time.png", cfg.time_limit_s),
        "success vs time",
    )
    rep.figure(
        plot_peak_force(rows, strategies, run / "peak_force.png", cfg.max_force_n),
        "peak contact force per trial",
    )
    ex = plot_examples(rows, strategies, run / "example_forces.png", run / "example_paths.png")
    if ex:
        rep.figure(ex[0], "example force traces (Fz)")
        rep.figure(ex[1], "example TCP paths in the plate plane (hole at +)")
    if cfg.gif and cfg.examples > 0:
        first = next(r for r in rows if r["trial"] == 0)
        params = {
            "episode": 1_000_000 + cfg.seed * 10_000, "start_mm": first["start_mm"],
            "time_limit_s": cfg.time_limit_s, "limits": doc["safety_limits"],
            "strategy": strategies[0], "model": str(cfg.model), "search_force_n": cfg.search_force_n,
            "contact_force_n": cfg.contact_force_n,
        }  # fmt: skip
        gif = render_peg_gif(scene_d, params, run / "trial0.gif")
        rep.text(
            f"Rendered example (trial 0, {strategies[0]}): trial0.gif"
            if gif
            else "No GIF: MuJoCo offscreen rendering has no GL context on this machine."
        )
    rep.write(run)

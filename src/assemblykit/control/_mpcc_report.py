"""Figures and report of the MPCC trials (:func:`assemblykit.control.mpcc.run_mpcc_trials`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def plot_success_vs_attempts(rows, strategies, path: Path, max_attempts: int) -> Path:
    """Share of trials assembled within k buckling attempts (seed 003 Fig. 9)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4))
    ks = np.arange(1, max_attempts + 1)
    for s in strategies:
        mine = [r for r in rows if r["strategy"] == s]
        att = np.array([r["attempts"] for r in mine if r["success"]])
        ax.step(ks, [(att <= k).sum() / max(1, len(mine)) for k in ks], where="post", label=s)
    ax.set_xlabel("buckling attempts allowed")
    ax.set_ylabel("share of trials assembled")
    ax.set_ylim(0, 1.02)
    ax.set_xticks(ks)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_alignment_error(rows, strategies, path: Path, tolerance_mm: float) -> Path | None:
    """Mean true |offset| per axis at each alignment image (seed 003 Fig. 8's analogue)."""
    learned = [s for s in strategies if any(r["alignment"] for r in rows if r["strategy"] == s)]
    if not learned:
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), sharey=True)
    for j, s in enumerate(learned):
        seqs = [r["alignment"] for r in rows if r["strategy"] == s and r["alignment"]]
        n = max(len(q) for q in seqs)
        for a, ax in enumerate(axes):
            mean = [
                np.mean([abs(q[t]["true_mm"][a]) for q in seqs if len(q) > t]) for t in range(n)
            ]
            mx = [np.max([abs(q[t]["true_mm"][a]) for q in seqs if len(q) > t]) for t in range(n)]
            ax.plot(range(n), mean, "o-", color=f"C{j}", label=f"{s} mean")
            ax.plot(range(n), mx, "--", color=f"C{j}", alpha=0.6, label=f"{s} max")
    for a, ax in enumerate(axes):
        ax.axhline(tolerance_mm, color="k", lw=0.8, ls=":", label=f"D = {tolerance_mm:g} mm")
        ax.set_xlabel("alignment iteration t (image index)")
        ax.set_title(f"true |Δ{'xy'[a]}| [mm]", fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_vision_panel(frames: dict[str, Any], path: Path, title: str) -> Path | None:
    """Raw cam_x image, ROI around the connector mask, mask, reference vs deviation."""
    from assemblykit.vision import crop_roi, plot_vision_panel

    mask = np.asarray(frames["mask"])
    ys, xs = np.nonzero(mask > 0)
    h, w = mask.shape
    centre = (float(xs.mean()), float(ys.mean())) if len(xs) else ((w - 1) / 2, (h - 1) / 2)
    size = max(16, h // 2)
    roi = crop_roi(frames["raw"], centre, size, output_size=size)
    return plot_vision_panel(
        frames["raw"], roi, mask, frames["reference"], frames["deviation"], path,
        title=title, centre=centre,
    )  # fmt: skip


def _rate(v: dict[str, Any]) -> str:
    lo, hi = v["ci95"] or (float("nan"), float("nan"))
    return f"{v['rate']:.3f} [{lo:.3f}, {hi:.3f}]"


def write_mpcc_report(run: Path, doc, rows, strategies, frames, cfg) -> None:
    from assemblykit.evaluate import Report

    s = doc["strategies"]
    ce = doc["calibration_error"]
    rep = Report(f"assemble mpcc: {cfg.trials} trials, seed {cfg.seed}")
    rep.text(
        "Seed 003 closed loop on the MPCC twin: calibrated placement with the §4.2 calibration "
        f"error ({ce['distribution']}, sigma = {ce['sigma_mm'][0]:.2f} / "
        f"{ce['sigma_mm'][1]:.2f} mm for the paper's mean |e| = 1.31 / 1.15 mm; drawn means "
        f"{ce['drawn_mean_abs_mm'][0]:.2f} / {ce['drawn_mean_abs_mm'][1]:.2f} mm), iterative "
        f"alignment (Algorithm 1, D = {cfg.tolerance_mm:g} mm, T = {cfg.max_iterations}) where a "
        f"model is given, spiral buckling search (0.1 mm rings, 8 directions, at most "
        f"{cfg.max_attempts} attempts; a budget above that equals it), fastening turn of the coupling ring to "
        f"{cfg.ring_angle_deg:g}°. Every strategy runs from the same start states. Scene: "
        f"{doc['scene']}. Safety: {doc['safety_limits']}. CIs: Wilson score, 95 %."
    )
    budgets = list(s[strategies[0]]["success_at"])
    rep.table(
        ["strategy", *[f"success ≤{k} [95% CI]" for k in budgets], "mean abs error after alignment x, y [mm]",
         "mean iterations", "peak force max [N]", "over-force trials", "safety stops"],
        [[k, *[_rate(s[k]["success_at"][b]) for b in budgets],
          s[k]["mean_abs_error_mm"], s[k]["mean_iterations"], s[k]["peak_force_max"], s[k]["safety_violations"], s[k]["safety_stops"]]
         for k in strategies],
        caption="success after at most k buckling attempts (seed 003 Table 3 / Fig. 9 analogue)",
    )  # fmt: skip
    rep.table(
        ["strategy", *next(iter(s.values()))["status_counts"].keys()],
        [[k, *s[k]["status_counts"].values()] for k in strategies],
        caption="trial outcomes",
    )
    rep.figure(
        plot_success_vs_attempts(rows, strategies, run / "success_vs_attempts.png", cfg.max_attempts),
        "success vs buckling attempts",
    )  # fmt: skip
    fig = plot_alignment_error(rows, strategies, run / "alignment_error.png", cfg.tolerance_mm)
    if fig:
        rep.figure(fig, "true alignment error vs iteration (mean and max over trials)")
    if frames is not None:
        title = f"MPCC twin {doc['scene']['height']}x{doc['scene']['width']} px, trial 0, cam_x"
        rep.figure(write_vision_panel(frames, run / "vision_panel.png", title), "vision panel")
    rep.write(run)

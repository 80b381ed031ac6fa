"""Figures and report of the CAEC trials (:func:`assemblykit.control.caec.run_caec_trials`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def success_curves(rows, strategies, runs: int, max_attempts: int) -> dict[str, np.ndarray]:
    """Per strategy ``(runs, max_attempts)``: share of a run's trials assembled within k."""
    out = {}
    for s in strategies:
        rates = np.zeros((runs, max_attempts))
        for r in range(runs):
            mine = [x for x in rows if x["strategy"] == s and x["run"] == r]
            att = np.array([x["attempts"] for x in mine if x["success"]])
            for j in range(max_attempts):
                rates[r, j] = (att <= j + 1).sum() / max(1, len(mine))
        out[s] = rates
    return out


def plot_success_curves(curves: dict[str, np.ndarray], path: Path) -> Path:
    """Success vs buckling iterations, mean and std over runs (seed 002 Fig. 10)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4))
    for j, (s, rates) in enumerate(curves.items()):
        ks = np.arange(1, rates.shape[1] + 1)
        sd = rates.std(axis=0, ddof=1) if len(rates) > 1 else np.zeros(rates.shape[1])
        ax.errorbar(ks + 0.06 * (j - len(curves) / 2), rates.mean(axis=0), yerr=sd, fmt="o-",
                    capsize=3, ms=3, label=s)  # fmt: skip
        ax.set_xticks(ks)
    ax.set_xlabel("buckling iterations allowed")
    ax.set_ylabel(f"success rate (mean ± std over {len(next(iter(curves.values())))} runs)")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_gates(rec: dict[str, Any], path: Path, title: str) -> Path:
    """g_v, g_h over one trial with the contact force (does the fusion shift to touch?)."""
    plt = _plt()
    t = np.asarray(rec["t"])
    g = np.asarray(rec["gates"])
    f = np.asarray(rec["force"])
    fig, ax = plt.subplots(figsize=(7, 3.8))
    ax.plot(t, g[:, 0], color="C0", label="g_v (vision)")
    ax.plot(t, g[:, 1], color="C3", label="g_h (touch)")
    press = np.asarray([ph == "press" for ph in rec["phase"]])
    if press.any():  # shade the press cycles (buckling attempts)
        edges = np.flatnonzero(np.diff(np.concatenate([[0], press.astype(int), [0]])))
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            ax.axvspan(t[a], t[min(b, len(t) - 1)], color="0.9", zorder=0)
    if rec.get("contact_t") is not None:
        ax.axvline(rec["contact_t"], color="k", ls=":", lw=1, label="contact begins")
    ax.set_xlabel("twin time [s]")
    ax.set_ylabel("mean gate value")
    ax.set_ylim(0, 1)
    ax2 = ax.twinx()
    ax2.plot(t, f, color="0.5", lw=0.8, label="|F| [N]")
    ax2.set_ylabel("male-on-female contact force |F| [N] (grey: press phase)")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize=7, loc="upper left")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _fmt_at(v: dict[str, Any]) -> str:
    sd = v["std"]
    return f"{v['mean']:.3f} ± {sd:.3f}" if sd is not None else f"{v['mean']:.3f}"


def write_caec_report(run: Path, doc, rows, strategies, recording, cfg) -> None:
    from assemblykit.evaluate import Report
    from assemblykit.sim.tactile import plot_tactile

    s = doc["strategies"]
    rep = Report(f"assemble caec: {cfg.runs} runs x {cfg.trials} trials, seed {cfg.seed}")
    rep.text(
        "Seed 002 closed loop on the CAEC twin: 6-DoF posture disturbances (§4.2: "
        f"{doc['disturbance']}), then the 125 Hz servo (Algorithm 1, "
        f"stop at |Δp| < {cfg.stop_position_mm:g} mm and |Δr| < {cfg.stop_rotation_deg:g}°, at "
        f"most {cfg.max_cycles} cycles, {cfg.reservo_cycles} after a blocked press) and buckling "
        f"attempts (at most {cfg.max_attempts}) with re-servo. Every model runs from the same "
        f"start states. Proposed: {doc['proposed']}. Tests: {doc['test']}. Safety: "
        f"{doc['safety_limits']}."
    )
    budgets = list(s[strategies[0]]["success_at"])
    rep.table(
        ["strategy", *[f"success ≤{k} (mean ± std over runs)" for k in budgets],
         "mean |error| at first press dx, dy, dz [mm], rx, ry, rz [deg]", "mean servo cycles",
         "peak force max [N]", "over-force trials", "safety stops"],
        [[k, *[_fmt_at(s[k]["success_at"][b]) for b in budgets], s[k]["mean_abs_error"],
          s[k]["mean_servo_cycles"], s[k]["peak_force_max"], s[k]["safety_violations"], s[k]["safety_stops"]]
         for k in strategies],
        caption="success after at most k buckling iterations (seed 002 Fig. 10 analogue)",
    )  # fmt: skip
    if doc["p_values"]:
        rep.table(
            ["baseline", *[f"p (≤{k})" for k in budgets]],
            [[b, *[v[k]["p_value"] for k in budgets]] for b, v in doc["p_values"].items()],
            caption=f"two-sample t-tests of {doc['proposed']} against each baseline over runs",
        )
    rep.table(
        ["strategy", *next(iter(s.values()))["status_counts"].keys()],
        [[k, *s[k]["status_counts"].values()] for k in strategies],
        caption="trial outcomes",
    )
    rep.figure(run / "success_curves.png", "success vs buckling iterations, mean ± std over runs")
    if recording is not None:
        if "gates" in recording:
            shift = doc.get("gate_shift")
            rep.figure(
                plot_gates(recording, run / "gates.png", f"{recording['strategy']}, run 0 trial 0"),
                f"gate values over one trial (servo, then press); {shift}",
            )
        if recording.get("taxels_raw") is not None:
            plot_tactile(
                np.asarray(recording["taxels_raw"]), np.asarray(recording["taxels_filtered"]),
                run / "tactile.png", title="largest contact force of run 0 trial 0",
            )  # fmt: skip
            rep.figure(run / "tactile.png", "tactile images, raw and Kalman-filtered")
    rep.write(run)

"""Run every benchmark in a quick but meaningful configuration; write ``benchmarks/results.md``.

What ``make bench`` runs. Each benchmark is a subprocess (a fresh interpreter: no import or
thread state leaks from one into the next); the scripts of this folder write their figures
as JSON (``--json``), the older table printers (encodings, kNN-DTW) are parsed from their
output. Every ratio compares ours with a peer measured in the same run on the same machine.
The table has one row per measurement: ours, the peer, the ratio, the target and whether
it is met (or the gap, named). The raw figures go to ``benchmarks/results.json``.

    .venv/bin/python benchmarks/run_all.py             # all (~10-15 min on 2 cores)
    .venv/bin/python benchmarks/run_all.py --only twin,latency-dsnn

The machine's load is printed with the results: on a shared machine wall-clock figures
include other processes' turns (CPU-time figures are given where the script measures them).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
PY = sys.executable
CLI = [str(Path(PY).parent / "assemblykit")]
ENCODINGS = ("rp", "gasf", "gadf", "mtf")
START = time.perf_counter()
LAST_CPU_S = 0.0  # CPU seconds of the last command and its children


def _log(msg: str) -> None:
    print(f"[{time.perf_counter() - START:6.0f} s] {msg}", flush=True)


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _run(cmd: list[str], *, timeout: float = 900, env: dict | None = None) -> tuple[str, float]:
    """Run ``cmd``; return (stdout, wall seconds); raise with the tail of stderr on failure."""
    global LAST_CPU_S
    t0, c0 = time.perf_counter(), _children_cpu()
    e = dict(os.environ, MPLBACKEND="Agg", PYTHONWARNINGS="ignore", **(env or {}))
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=e, cwd=ROOT)
    wall = time.perf_counter() - t0
    LAST_CPU_S = _children_cpu() - c0
    if done.returncode != 0:
        tail = " | ".join((done.stderr or done.stdout).strip().splitlines()[-3:])
        raise RuntimeError(f"{' '.join(map(str, cmd[1:3]))} failed ({done.returncode}): {tail}")
    return done.stdout, wall


def _json_of(script: str, args: list[str], tmp: Path, **kw) -> dict:
    out = tmp / f"{Path(script).stem}-{abs(hash(tuple(args)))}.json"
    _run([PY, str(HERE / script), *args, "--json", str(out)], **kw)
    return json.loads(out.read_text(encoding="utf-8"))


# ----------------------------------------------------------------------------- benchmarks


def bench_encodings(tmp: Path) -> dict:
    out, _ = _run(
        [PY, str(HERE / "encodings.py"), "--n", "500", "--repeats", "3", "--no-memory",
         "--only", ",".join(ENCODINGS)]
    )  # fmt: skip
    res = {}
    for line in out.splitlines():
        parts = line.split()
        if parts and parts[0] in ENCODINGS and len(parts) >= 4:
            ours, peer = (float(p.replace(",", "")) for p in parts[1:3])
            res[parts[0]] = {"ours_series_s": ours, "pyts_series_s": peer}
    if set(res) != set(ENCODINGS):
        raise RuntimeError(f"encodings.py printed no row for {sorted(set(ENCODINGS) - set(res))}")
    return {"n": 500, "length": 150, "threads": 1, "cases": res}


def bench_knn_dtw(tmp: Path) -> dict:
    out, _ = _run(
        [PY, str(HERE / "knn_dtw.py"), "--datasets", "GunPoint", "--windows", "0.1", "1.0",
         "--no-matrix", "--n-jobs", "1"]
    )  # fmt: skip
    rows = []
    for line in out.splitlines():
        m = re.match(r"GunPoint\s+(\d+)\s+(\d+)\s+(\d+)\s+([\d.]+)\s+([\d.]+)\s+([\d.]+)", line)
        if m:
            rows.append({"window": float(m[4]), "ours_s": float(m[5]), "aeon_s": float(m[6])})
    if not rows:
        raise RuntimeError("knn_dtw.py printed no GunPoint row")
    return {"dataset": "GunPoint", "n_jobs": 1, "identical_predictions": True, "rows": rows}


def bench_minirocket(tmp: Path) -> dict:
    return _json_of("throughput.py", ["minirocket", "--dataset", "GunPoint", "--repeats", "5"], tmp)


def bench_training(tmp: Path) -> dict:
    return _json_of("throughput.py", ["training", "--epochs", "2"], tmp)


def bench_render(tmp: Path) -> dict:
    return _json_of("throughput.py", ["render", "--frames", "100", "--size", "128"], tmp)


def bench_twin(tmp: Path) -> dict:
    return _json_of("twin.py", ["--episodes", "4", "--workers", "2"], tmp)


def _latency(spec: str, tmp: Path) -> dict:
    args = ["--spec", spec, "--backend", "both", "--threads", "1", str(os.cpu_count() or 1),
            "--cycles", "1000", "--warmup", "20"]  # fmt: skip
    return _json_of("control_latency.py", args, tmp)


def bench_latency_dnn(tmp: Path) -> dict:
    return _latency("dnn-regression:hidden_units=128-96-128,max_epochs=5", tmp)


def bench_latency_cnn1d(tmp: Path) -> dict:
    return _latency("cnn1d:max_epochs=5", tmp)


def bench_latency_dsnn(tmp: Path) -> dict:
    args = ["--dsnn", "--backend", "both", "--threads", "1", str(os.cpu_count() or 1),
            "--dsnn-repeats", "1000", "--dsnn-budget-s", "45"]  # fmt: skip
    return _json_of("control_latency.py", args, tmp)


def bench_latency_hvdssn(tmp: Path) -> dict:
    # seed 002's causal step, cpu config, against its 8 ms cycle (the paper config takes
    # seconds per step on a CPU: `control_latency.py --hvdssn paper`)
    args = ["--hvdssn", "cpu", "--backend", "both", "--threads", "1", str(os.cpu_count() or 1),
            "--dsnn-repeats", "1000", "--dsnn-budget-s", "45"]  # fmt: skip
    return _json_of("control_latency.py", args, tmp)


def bench_scaleout(tmp: Path) -> dict:
    # `simulate peg` and `assemble peg` with 1 and 2 workers, outputs compared (scaleout.py)
    return _json_of("scaleout.py", ["--workers", "2", "--trials", "40"], tmp)


def bench_onnx_vs_torch(tmp: Path) -> dict:
    # `assemble peg --predictor torch` vs `--predictor onnx` on the same seeds, paired: a
    # quick joint-torque DNN trained here; spiral (no model) checks the pairing
    args = ["--trials", "20", "--seed", "11", "--time-limit", "10",
            "--strategy", "search-and-hop", "--strategy", "spiral"]  # fmt: skip
    return _json_of("onnx_vs_torch.py", args, tmp, env={"OMP_NUM_THREADS": "1"})


BENCHMARKS = {
    "encodings": bench_encodings,
    "knn-dtw": bench_knn_dtw,
    "minirocket": bench_minirocket,
    "training": bench_training,
    "twin": bench_twin,
    "render": bench_render,
    "latency-dnn": bench_latency_dnn,
    "latency-cnn1d": bench_latency_cnn1d,
    "latency-dsnn": bench_latency_dsnn,
    "latency-hvdssn": bench_latency_hvdssn,
    "scaleout": bench_scaleout,
    "onnx-vs-torch": bench_onnx_vs_torch,
}


# ----------------------------------------------------------------------------- the table


def _f(x: float, unit: str = "", digits: int = 3) -> str:
    if x is None:
        return "—"
    if abs(x) >= 1000:
        return f"{x:,.0f}{unit}"
    return f"{x:.{digits}g}{unit}" if abs(x) < 1 else f"{x:.{max(digits - 1, 1)}f}{unit}"


def _yes(ok: bool, gap: str = "") -> str:
    return "yes" if ok else (f"no: {gap}" if gap else "no")


def rows_for(name: str, r: dict) -> list[list[str]]:
    """Table rows ``[measurement, ours, peer, ratio, target, met?]`` of one benchmark."""
    out: list[list[str]] = []
    if name == "encodings":
        for case, v in r["cases"].items():
            ratio = v["ours_series_s"] / v["pyts_series_s"]
            out.append([
                f"{case.upper()} encoding, series/s ({r['n']} x {r['length']}, 1 thread)",
                _f(v["ours_series_s"]), f"pyts {_f(v['pyts_series_s'])}", f"{ratio:.2f}x",
                "≥ 1x pyts", _yes(ratio >= 1.0, f"{ratio:.2f}x"),
            ])  # fmt: skip
    elif name == "knn-dtw":
        for v in r["rows"]:
            ratio = v["aeon_s"] / v["ours_s"]
            out.append([
                f"kNN-DTW fit+predict {r['dataset']}, window {v['window']:g}, 1 thread [s]",
                _f(v["ours_s"]), f"aeon {_f(v['aeon_s'])}", f"{ratio:.2f}x faster",
                "≥ 1x aeon, same predictions", _yes(ratio >= 1.0, f"{ratio:.2f}x"),
            ])  # fmt: skip
    elif name == "minirocket":
        ratio = r["overhead_ratio"]
        out.append([
            f"MiniRocket fit+predict {r['dataset']} [s] (ours: registered pipeline)",
            _f(r["ours_s"]), f"aeon {_f(r['aeon_s'])}", f"{ratio:.3f} (time ratio)",
            "overhead ≤ 1.10, same predictions",
            _yes(ratio <= 1.10 and r["identical_predictions"],
                 f"{ratio:.2f}, identical={r['identical_predictions']}"),
        ])  # fmt: skip
    elif name == "training":
        peer = r["networks"][r["peer"]]["s_per_epoch"]
        for net, v in r["networks"].items():
            out.append([
                f"training s/epoch, {net} ({r['n']} x {tuple(r['shape'])}, quick, 1 thread)",
                _f(v["s_per_epoch"]), f"{r['peer']} {_f(peer)}", f"{v['ratio_vs_peer']:.1f}x",
                "— (no published target)", "n/a",
            ])  # fmt: skip
    elif name == "twin":
        out.append([
            f"peg twin physics steps per CPU second ({r['episodes']} episodes)",
            _f(r["steps_per_cpu_s"]), "—", "—", "—", "n/a",
        ])  # fmt: skip
        rtf = r["realtime_factor_per_core"]
        out.append([
            "peg twin real-time factor per core (CPU time)", f"{rtf:.1f}x", "real time 1x",
            f"{rtf:.1f}x", "≥ 20x", _yes(rtf >= 20, f"{rtf:.1f}x"),
        ])  # fmt: skip
    elif name == "render":
        if "error" in r:
            out.append(["MPCC rendered frames/s per core (128 px)", "failed", "—", "—", "—",
                        f"no: {r['error']}"])  # fmt: skip
        else:
            fps = r["frames_per_cpu_s"]
            # seed 003 aligns on one image pair (2 cameras) per 43 ms response: 2 / 0.043 s
            need = 2 / 0.043
            out.append([
                f"MPCC rendered frames per CPU second ({r['size']} px, MUJOCO_GL={r['gl']})",
                _f(fps), f"{need:.1f} (2 cameras / 43 ms)", f"{fps / need:.1f}x",
                "≥ 46.5 frames/s", _yes(fps >= need, f"{fps:.1f}"),
            ])  # fmt: skip
    elif name.startswith("latency"):
        torch_rows = [row for row in r["rows"] if row["backend"] == "torch"]
        torch_p99 = {row["threads"]: row["p99_ms"] for row in torch_rows}
        torch_part_p99 = {
            (part, row["threads"]): row[part]["p99_ms"]
            for row in torch_rows
            for part in ("predict", "controller", "cpu")
            if part in row
        }
        what = {
            "latency-dsnn": "DSNN cpu config predict_step",
            "latency-hvdssn": "HV-DSSN cpu config predict_step (seed 002, 18 x 64 x 64)",
        }.get(name, f"{r['model'].split(':')[0]} predict-and-command (peg, 1 x 20 x 10)")
        for row in r["rows"]:
            ours = f"{row['p50_ms']:.3f} / {row['p99_ms']:.3f} / {row['max_ms']:.3f}"
            peer, ratio = "—", "—"
            if row["backend"] == "onnx" and row["threads"] in torch_p99:
                peer = f"torch p99 {torch_p99[row['threads']]:.3f}"
                ratio = f"{row['p99_ms'] / torch_p99[row['threads']]:.2f}"
            met = _yes(row["met"], f"p99 {row['p99_ms']:.2f} ms > {row['target_ms']:g} ms")
            backend = "ONNX Runtime" if row["backend"] == "onnx" else "torch"
            out.append([
                f"{what}, {backend}, {row['threads']} thread(s), p50/p99/max ms over "
                f"{row['cycles']} cycles",
                ours, peer, ratio, f"p99 ≤ {row['target_ms']:g} ms", met,
            ])  # fmt: skip
            parts = {
                "predict": "the predictor call",
                "controller": "the step without the twin's IK (the arm's side on hardware)",
                "cpu": "the step's CPU time (wall minus other processes' turns)",
            }
            for part, label in parts.items():
                p = row.get(part)
                if not p:
                    continue
                peer_p = torch_part_p99.get((part, row["threads"]))
                vs = row["backend"] == "onnx" and peer_p
                out.append([
                    f"  … of which {label} ({backend}, {row['threads']} thread(s), "
                    f"{p['cycles']} values)" if part == "predict" else
                    f"  … {label} ({backend}, {row['threads']} thread(s))",
                    f"{p['p50_ms']:.3f} / {p['p99_ms']:.3f} / {p['max_ms']:.3f}",
                    f"torch p99 {peer_p:.3f}" if vs else "—",
                    f"{p['p99_ms'] / peer_p:.2f}" if vs else "—",
                    f"p99 ≤ {p['target_ms']:g} ms",
                    _yes(p["met"], f"p99 {p['p99_ms']:.2f} ms > {p['target_ms']:g} ms"),
                ])  # fmt: skip
    elif name == "scaleout":
        w = str(r["workers"][-1])
        load = max(r["load_average"]["start"][0], r["load_average"]["end"][0])
        for part in ("simulate", "assemble"):
            v = r[part]
            w1, wn = v["wall_s"]["1"], v["wall_s"][w]
            speed = w1 / wn
            gap = f"{speed:.2f}x, identical results: {'yes' if v['identical'] else 'NO'}"
            if speed < 1.2 and load > r["cpus"]:
                gap += f"; load average {load:.1f} on {r['cpus']} cores: no idle core to use"
            out.append([
                f"`{part} peg` wall time, --workers {w} ({v['config']}) [s] "
                f"(CPU s: {v['cpu_s'][w]:.1f} vs {v['cpu_s']['1']:.1f})",
                _f(wn), f"--workers 1 {_f(w1)}", f"{speed:.2f}x speed-up",
                "≥ 1.2x, identical results",
                "yes (identical results)" if speed >= 1.2 and v["identical"] else f"no: {gap}",
            ])  # fmt: skip
    elif name == "onnx-vs-torch":
        for strategy, v in r["strategies"].items():
            n, s = v["trials"], v["successes"]
            p = v["mcnemar_p"]
            learned = v.get("learned", True)
            gap = f"McNemar p = {p:.3g}" if learned else f"only {v['identical']}/{n} identical"
            out.append([
                f"`assemble peg` {strategy}, ONNX Runtime vs torch, {n} paired trials (seed "
                f"{r['seed']}): successes; same outcome {v['same_outcome']}/{n}, only torch / "
                f"only ONNX {v['only_torch']}/{v['only_onnx']}",
                f"ONNX {s['onnx']}/{n}", f"torch {s['torch']}/{n}", f"McNemar p = {p:.3g}",
                "no difference (exact McNemar p ≥ 0.05)" if learned
                else "identical trials (no model)",
                _yes(p >= 0.05 if learned else v["identical"] == n, gap),
            ])  # fmt: skip
    return out


def write_markdown(results: dict, errors: dict, path: Path, meta: dict) -> None:
    head = ["measurement", "ours", "peer", "ratio", "target", "met?"]
    lines = [
        "# Benchmarks",
        "",
        f"Written by `make bench` (`benchmarks/run_all.py`) on {meta['date']}: {meta['cpus']} CPUs "
        f"({meta['machine']}), Python {meta['python']}, load average {meta['load_before']:.1f} "
        f"before and {meta['load_after']:.1f} after the run ({meta['wall_s']:.0f} s). The machine "
        "is shared: wall-clock figures include other processes' turns. Each ratio compares ours "
        "with the peer measured in the same run. Raw figures: `benchmarks/results.json`.",
        "",
    ]
    if "rerun" in meta:
        lines += [
            f"Rows of {', '.join(meta['rerun']['names'])} were re-measured on "
            f"{meta['rerun']['date']} (`run_all.py --only ...`).",
            "",
        ]
    lines += [
        "| " + " | ".join(head) + " |",
        "|" + "|".join("---" for _ in head) + "|",
    ]
    order = list(BENCHMARKS)
    for name in order:
        if name in results:
            try:
                rows = rows_for(name, results[name])
            except (KeyError, TypeError, ZeroDivisionError) as exc:
                rows = [[name, "—", "—", "—", "—", f"no: bad result ({exc!r})"]]
        elif name in errors:
            rows = [[name, "failed", "—", "—", "—", f"no: {errors[name]}"]]
        else:
            continue
        lines += ["| " + " | ".join(c.replace("|", "/") for c in row) + " |" for row in rows]
    lines += [
        "",
        "Notes: encodings and kNN-DTW come from `benchmarks/encodings.py` / `knn_dtw.py` (the "
        "latter asserts identical predictions to aeon, else it fails); latency rows time the "
        "strategy step on the peg twin (`benchmarks/control_latency.py`: model forward, "
        "strategy decision, safety checks and the twin's inverse kinematics behind the "
        "command; physics excluded) after 20 warm-up cycles, with sub-rows for the predictor "
        "call, the step without the twin's IK (on hardware the arm's controller does it) and "
        "the step's CPU time (on a loaded machine the wall-clock p99 is mostly other "
        "processes' turns; the CPU-time p99 is what the code costs); the DSNN "
        "rows time `predict_step` on one image pair (up to 1000 calls or 45 s per setting, 5 warm-up). Training rows use "
        "skorch's per-epoch duration, first epoch excluded (`benchmarks/throughput.py "
        "training`). Scale-out rows (`benchmarks/scaleout.py`) time the CLI commands end to end "
        "(process start included, one thread per process) and compare the datasets / "
        "per-trial CSVs of the two runs. The ONNX-vs-torch rows (`benchmarks/onnx_vs_torch.py`) "
        "run the same start states with each backend: contact makes the trajectories chaotic, "
        "so equal rates are tested as no difference in a paired test, not as equality.",
        "",
    ]
    path.write_text("\n".join(lines), encoding="utf-8")


def main(argv: list[str] | None = None) -> Path:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", help=f"comma-separated subset of {', '.join(BENCHMARKS)}")
    ap.add_argument("--out", default=str(HERE / "results.md"))
    args = ap.parse_args(argv)
    names = [s for s in (args.only or "").split(",") if s] or list(BENCHMARKS)
    unknown = set(names) - set(BENCHMARKS)
    if unknown:
        ap.error(f"unknown benchmarks {sorted(unknown)}; known: {', '.join(BENCHMARKS)}")
    load_before = os.getloadavg()[0]
    results, errors = {}, {}
    with tempfile.TemporaryDirectory(prefix="assemblykit-bench-") as t:
        tmp = Path(t)
        for i, name in enumerate(names, 1):
            _log(f"({i}/{len(names)}) {name} ...")
            t0 = time.perf_counter()
            try:
                results[name] = BENCHMARKS[name](tmp)
                _log(f"({i}/{len(names)}) {name} done in {time.perf_counter() - t0:.0f} s")
            except (RuntimeError, subprocess.TimeoutExpired, OSError, ValueError) as exc:
                errors[name] = str(exc)[:300]
                _log(f"({i}/{len(names)}) {name} FAILED: {errors[name]}")
    meta = {
        "date": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "cpus": os.cpu_count(),
        "machine": platform.processor() or platform.machine(),
        "python": platform.python_version(),
        "load_before": load_before,
        "load_after": os.getloadavg()[0],
        "wall_s": time.perf_counter() - START,
    }
    out = Path(args.out)
    if args.only and out.with_suffix(".json").is_file():
        # a partial run updates its rows; the others keep the figures of the last full run
        old = json.loads(out.with_suffix(".json").read_text(encoding="utf-8"))
        kept = {
            k: v for k, v in old.get("results", {}).items() if k not in names and k in BENCHMARKS
        }
        results = {**kept, **results}
        errors = {
            k: v for k, v in old.get("errors", {}).items() if k not in results and k in BENCHMARKS
        } | errors
        meta["rerun"] = {"names": names, "date": meta["date"]}
        meta = {**old.get("meta", {}), "rerun": meta["rerun"]}
    raw = {"meta": meta, "results": results, "errors": errors}
    out.with_suffix(".json").write_text(json.dumps(raw, indent=2, default=str), encoding="utf-8")
    write_markdown(results, errors, out, meta)
    print(out.read_text(encoding="utf-8"))
    print(f"wrote {out}")
    return out


if __name__ == "__main__":
    main()

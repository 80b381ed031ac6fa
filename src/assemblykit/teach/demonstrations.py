"""Teaching mode in the twin: a simulated operator guides the tool along a template.

Seed 004 §2.3.4: the operator moves the arm by hand (brake currents on joints 3-6) along
a 3D-printed rectangle, triangle or circle template fixed in a 30 mm x 30 mm opening of the
control-box lid; joint states are recorded at 100 Hz and the tcp pose is computed by
forward kinematics of the URDF (tf2). Here the operator is a generative model of one
demonstration:

- **template placement**: centre within ``placement_mm`` of the nominal spot, rotated by up
  to ``placement_deg``, lid height within 2 mm;
- **approach from above**: from a ready pose ~0.15 m over the lid the hand moves over the
  start point and descends (minimum-jerk, the horizontal motion finishing first);
- **habit**: the loop starts near the template's first vertex (within ``start_jitter`` of
  the loop; the circle at its 0 degree point) and runs counter-clockwise, clockwise with
  ``reverse_probability``; ``start_jitter=0.5, reverse_probability=0.5`` is an operator
  without habits;
- **speed profile**: one loop in ``trace_seconds``, slower near corners, with a slow
  speed wobble, 0-2 **pauses** of 0.1-0.4 s, a dwell at the end;
- **corner rounding**: the template path smoothed along its arc length with a Gaussian of
  ``corner_radius_mm`` (a nozzle cuts corners);
- **tremor**: 7-12 Hz physiological tremor plus slow drift, 0.1-0.4 mm RMS;
- **tool attitude**: the nozzle held near vertical with slow tilt and yaw wander.

Template sizes (the paper gives only the 30 mm opening): rectangle 30 x 22 mm, equilateral
triangle of side 30 mm, circle of diameter 30 mm.

The tcp path is turned into joint angles by damped-least-squares IK (what the arm's joints
do while the hand moves the tool), joint velocities are differentiated (reported in output
RPM), motor currents are the teaching mode's gravity-compensation current plus the brake
current opposing the motion, and the pose columns come from forward kinematics of the
recorded joint angles, as tf2 computes them on the robot.

Files: ``<pattern>_<k>_raw.csv`` (the whole recording) and ``<pattern>_<k>.csv`` (trimmed,
:mod:`assemblykit.teach.preprocess`), plus ``demonstrations.json`` (config and per-file
parameters). :func:`read_demonstrations` reads such a folder, or users' own recordings with
at least the ``timestamp`` and pose columns, into a :class:`~assemblykit.data.Dataset`.
"""

from __future__ import annotations

import dataclasses
import json
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from assemblykit._io import atomic_path, write_json
from assemblykit.config import Config
from assemblykit.data import Dataset
from assemblykit.errors import ConfigError, DataError, FormatError
from assemblykit.teach.arm import ArmModel, load_arm, urdf_text
from assemblykit.teach.kinematics import (
    forward_kinematics,
    pose_matrix,
    solve_ik,
    tcp_pose,
    track_poses,
)
from assemblykit.teach.motor import BRAKE_CURRENTS, brake_current, motor, rad_s_to_rpm
from assemblykit.teach.preprocess import (
    POSE_CHANNELS,
    POSE_UNITS,
    SERIES_LENGTH,
    TRIM_BUFFER,
    Z_THRESHOLD,
    fix_length,
    pose_series,
    trim_table,
)

PATTERNS = ("rectangle", "triangle", "circle")
N_JOINTS = 6
JOINT_COLUMNS = {
    "rad": [f"joint{i}_rad" for i in range(1, N_JOINTS + 1)],
    "deg": [f"joint{i}_deg" for i in range(1, N_JOINTS + 1)],
    "rpm": [f"joint{i}_rpm" for i in range(1, N_JOINTS + 1)],
    "current": [f"joint{i}_current" for i in range(1, N_JOINTS + 1)],
}
#: Columns of a recorded demonstration (seed 004 §2.3.4), in file order.
CSV_COLUMNS = (
    ["timestamp", "frame"]
    + JOINT_COLUMNS["rad"]
    + JOINT_COLUMNS["deg"]
    + JOINT_COLUMNS["rpm"]
    + JOINT_COLUMNS["current"]
    + list(POSE_CHANNELS)
)
#: Columns a user's own recording must have to be read.
REQUIRED_COLUMNS = ("timestamp", *POSE_CHANNELS)
MANIFEST = "demonstrations.json"
_NOMINAL_Q = np.array([np.pi / 2, 0.636, 0.0, 1.599, 0.0, 0.906])  # nozzle down over (0.30, 0)


@dataclasses.dataclass
class TeachConfig(Config):
    """How the simulated operator demonstrates (lengths in m unless the name says mm)."""

    config_type: ClassVar[str] = "teach-record"

    patterns: list[str] = dataclasses.field(default_factory=lambda: list(PATTERNS))
    n_per_class: int = 15
    seed: int = 0
    rate_hz: float = 100.0
    template_center: list[float] = dataclasses.field(default_factory=lambda: [0.30, 0.0])
    lid_z: float = 0.10
    placement_mm: float = 8.0
    placement_deg: float = 10.0
    ready_height: list[float] = dataclasses.field(default_factory=lambda: [0.13, 0.20])
    approach_seconds: list[float] = dataclasses.field(default_factory=lambda: [1.0, 1.8])
    trace_seconds: list[float] = dataclasses.field(default_factory=lambda: [3.0, 6.4])
    corner_radius_mm: list[float] = dataclasses.field(default_factory=lambda: [0.5, 3.0])
    tremor_mm: list[float] = dataclasses.field(default_factory=lambda: [0.1, 0.4])
    pauses_max: int = 2
    start_jitter: float = 0.05
    reverse_probability: float = 0.2
    tilt_deg: float = 3.0

    def __post_init__(self) -> None:
        bad = [p for p in self.patterns if p not in PATTERNS]
        if bad or not self.patterns:
            raise ConfigError(
                f"patterns must be a non-empty subset of {PATTERNS}, got {self.patterns}"
            )
        if not (isinstance(self.n_per_class, int) and self.n_per_class >= 1):
            raise ConfigError(f"n_per_class must be a positive integer, got {self.n_per_class!r}")
        if self.rate_hz <= 0:
            raise ConfigError(f"rate_hz must be positive, got {self.rate_hz}")
        for name in (
            "ready_height",
            "approach_seconds",
            "trace_seconds",
            "corner_radius_mm",
            "tremor_mm",
        ):
            v = getattr(self, name)
            if len(v) != 2 or not 0 <= v[0] <= v[1]:
                raise ConfigError(f"{name} must be [low, high] with 0 <= low <= high, got {v}")
        if not (0 <= self.start_jitter <= 0.5 and 0 <= self.reverse_probability <= 1):
            raise ConfigError("start_jitter must be in [0, 0.5] and reverse_probability in [0, 1]")
        if self.lid_z + self.ready_height[0] <= Z_THRESHOLD:
            raise ConfigError(
                f"lid_z + ready_height[0] must be above the {Z_THRESHOLD} m trim threshold"
            )


# ------------------------------------------------------------------------ templates


def template_outline(pattern: str) -> np.ndarray:
    """Vertices (k, 2) in mm of a polygon template, centred; the circle has none."""
    if pattern == "rectangle":
        return np.array([[-15.0, -11.0], [15.0, -11.0], [15.0, 11.0], [-15.0, 11.0]])
    if pattern == "triangle":
        h = 30.0 * np.sqrt(3) / 2
        return np.array([[-15.0, -h / 3], [15.0, -h / 3], [0.0, 2 * h / 3]])
    if pattern == "circle":
        return np.empty((0, 2))
    raise ConfigError(f"unknown pattern {pattern!r}; known: {PATTERNS}")


def template_path(
    pattern: str, n: int = 2400, corner_radius_mm: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """A closed template path sampled uniformly in arc length.

    Returns
    -------
    points : ndarray of shape (n, 2)
        mm, centred on the template centre, counter-clockwise.
    corner_distance : ndarray of shape (n,)
        Arc length (mm) to the nearest corner (inf for the circle).
    """
    u = np.arange(n) / n
    if pattern == "circle":
        pts = 15.0 * np.stack([np.cos(2 * np.pi * u), np.sin(2 * np.pi * u)], axis=1)
        return pts, np.full(n, np.inf)
    verts = template_outline(pattern)
    closed = np.vstack([verts, verts[:1]])
    seg = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    total = cum[-1]
    s = u * total
    pts = np.stack([np.interp(s, cum, closed[:, 0]), np.interp(s, cum, closed[:, 1])], axis=1)
    d = np.abs(s[:, None] - cum[None, :])
    corner_distance = np.minimum(d, total - d).min(axis=1)
    if corner_radius_mm > 0:
        # circular Gaussian smoothing along arc length: corners become arcs of ~radius
        sigma = corner_radius_mm / (total / n)
        half = int(np.ceil(4 * sigma))
        k = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma) ** 2)
        k /= k.sum()
        padded = np.concatenate([pts[-half:], pts, pts[:half]]) if half else pts
        pts = np.stack([np.convolve(padded[:, i], k, mode="valid") for i in range(2)], axis=1)
    return pts, corner_distance


# ------------------------------------------------------------------------ the operator


def _minimum_jerk(s: np.ndarray) -> np.ndarray:
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s**2)


def _smooth_noise(rng: np.random.Generator, n: int, rate: float, cutoff_hz: float) -> np.ndarray:
    """Unit-RMS low-pass Gaussian noise (a one-pole filter run forth and back)."""
    from scipy.signal import filtfilt

    a = np.exp(-2 * np.pi * cutoff_hz / rate)
    x = filtfilt([1 - a], [1, -a], rng.normal(size=n + 400))[200:-200]
    return x / (x.std() + 1e-12)


def _tremor(rng: np.random.Generator, n: int, rate: float, rms_mm: float) -> np.ndarray:
    """(n, 3) tremor in m: three 7-12 Hz components per axis plus slow drift."""
    t = np.arange(n) / rate
    out = np.zeros((n, 3))
    for axis in range(3):
        for _ in range(3):
            f = rng.uniform(7.0, 12.0)
            out[:, axis] += rng.uniform(0.5, 1.0) * np.sin(
                2 * np.pi * f * t + rng.uniform(0, 2 * np.pi)
            )
        out[:, axis] *= rms_mm / (out[:, axis].std() + 1e-12)
        out[:, axis] += 0.8 * rms_mm * _smooth_noise(rng, n, rate, 0.4)
    out[:, 2] *= 0.5  # the template guides the nozzle: less play vertically
    return out * 1e-3


@dataclasses.dataclass
class Demonstration:
    """One simulated demonstration: the raw recording's columns and its draw."""

    pattern: str
    columns: dict[str, np.ndarray]
    params: dict[str, Any]


def simulate_demonstration(
    pattern: str,
    rng: np.random.Generator,
    cfg: TeachConfig | None = None,
    arm: ArmModel | None = None,
) -> Demonstration:
    """Simulate one teaching-mode demonstration of ``pattern`` (see the module docstring)."""
    cfg = cfg or TeachConfig()
    arm = arm or load_arm()
    rate = cfg.rate_hz
    dt = 1.0 / rate
    # -- draw the template placement and the operator's habits
    center = (
        np.asarray(cfg.template_center, float) + rng.uniform(-1, 1, 2) * cfg.placement_mm * 1e-3
    )
    theta = np.deg2rad(rng.uniform(-cfg.placement_deg, cfg.placement_deg))
    lid_z = cfg.lid_z + rng.uniform(-0.002, 0.002)
    radius = rng.uniform(*cfg.corner_radius_mm)
    trace_s = rng.uniform(*cfg.trace_seconds)
    approach_s = rng.uniform(*cfg.approach_seconds)
    hover_s = rng.uniform(0.2, 0.5)
    dwell_s = rng.uniform(0.2, 0.6)
    tremor_mm = rng.uniform(*cfg.tremor_mm)
    clockwise = bool(rng.uniform() < cfg.reverse_probability)
    start_u = rng.uniform(-cfg.start_jitter, cfg.start_jitter) % 1.0
    overshoot = rng.uniform(0.0, 0.04)
    pts, corner_d = template_path(pattern, corner_radius_mm=radius)
    if clockwise:
        pts, corner_d = pts[::-1].copy(), corner_d[::-1].copy()
    n_path = len(pts)
    # -- speed along the path: slower near corners, slow wobble, accelerate/decelerate ends
    n_trace = max(int(round(trace_s * rate)), 10)
    u_grid = np.linspace(0, 1 + overshoot, 4000)
    idx = ((start_u + u_grid) * n_path).astype(int) % n_path
    w = 0.3 + 0.7 * (1 - np.exp(-((corner_d[idx] / 4.0) ** 2)))
    w *= 1 + rng.uniform(0.1, 0.3) * np.sin(
        2 * np.pi * (rng.integers(1, 3) * u_grid + rng.uniform())
    )
    w *= 0.25 + 0.75 * _minimum_jerk(np.minimum(u_grid, 1 + overshoot - u_grid) / 0.06)
    t_of_u = np.concatenate([[0.0], np.cumsum(1 / w[1:] + 1 / w[:-1])])
    t_of_u *= (n_trace - 1) / t_of_u[-1]
    u_trace = np.interp(np.arange(n_trace), t_of_u, u_grid)
    for _ in range(int(rng.integers(0, cfg.pauses_max + 1))):
        at = int(rng.integers(n_trace // 10, n_trace - n_trace // 10))
        hold = int(round(rng.uniform(0.1, 0.4) * rate))
        u_trace = np.insert(u_trace, at, np.full(hold, u_trace[at]))
    # positions on the lid, template frame (mm) -> world (m)
    fine = (start_u + u_trace) * n_path
    i0 = np.floor(fine).astype(int)
    frac = (fine - i0)[:, None]
    p_local = pts[i0 % n_path] * (1 - frac) + pts[(i0 + 1) % n_path] * frac
    c, s = np.cos(theta), np.sin(theta)
    p_xy = center + 1e-3 * p_local @ np.array([[c, s], [-s, c]])
    trace = np.column_stack([p_xy, np.full(len(p_xy), lid_z)])
    # -- approach from above: from the ready pose over the lid down to the start point
    ready = np.array(
        [*(center + rng.uniform(-0.03, 0.03, 2)), lid_z + rng.uniform(*cfg.ready_height)]
    )
    n_hover = int(round(hover_s * rate))
    n_app = int(round(approach_s * rate))
    sa = np.arange(1, n_app + 1) / n_app
    s_xy = _minimum_jerk(sa / 0.7)[:, None]
    s_z = _minimum_jerk(sa)
    approach = np.column_stack(
        [ready[:2] + (trace[0, :2] - ready[:2]) * s_xy, ready[2] + (trace[0, 2] - ready[2]) * s_z]
    )
    n_dwell = int(round(dwell_s * rate))
    path = np.vstack(
        [np.repeat(ready[None], n_hover, 0), approach, trace, np.repeat(trace[-1:], n_dwell, 0)]
    )
    n = len(path)
    path = path + _tremor(rng, n, rate, tremor_mm)
    # -- attitude: nozzle near vertical, slow tilt and yaw wander
    T0 = forward_kinematics(arm, _NOMINAL_Q)
    yaw0 = float(np.arctan2(T0[1, 0], T0[0, 0]))
    tilt = np.deg2rad(cfg.tilt_deg)
    rpy = np.column_stack(
        [
            0.5 * tilt * _smooth_noise(rng, n, rate, 0.3),
            0.5 * tilt * _smooth_noise(rng, n, rate, 0.3),
            yaw0 + 0.7 * tilt * _smooth_noise(rng, n, rate, 0.2),
        ]
    )
    targets = pose_matrix(np.column_stack([path, rpy]))
    q_start = solve_ik(arm, targets[0], _NOMINAL_Q, max_iter=300).q
    q, ik_err = track_poses(arm, targets, q_start)
    # -- what the drivers report
    q_dot = np.gradient(q, dt, axis=0)
    current = _teaching_currents(q, q_dot)
    jitter = rng.uniform(0.0, 0.0008, n)  # a ROS 2 timer at 100 Hz is late by a fraction of a ms
    timestamps = np.arange(n) * dt + jitter
    pose = tcp_pose(arm, q)
    columns: dict[str, np.ndarray] = {"timestamp": timestamps, "frame": np.arange(n)}
    for j in range(N_JOINTS):
        columns[JOINT_COLUMNS["rad"][j]] = q[:, j]
    for j in range(N_JOINTS):
        columns[JOINT_COLUMNS["deg"][j]] = np.rad2deg(q[:, j])
    for j in range(N_JOINTS):
        columns[JOINT_COLUMNS["rpm"][j]] = rad_s_to_rpm(q_dot[:, j])
    for j in range(N_JOINTS):
        columns[JOINT_COLUMNS["current"][j]] = current[:, j] + rng.normal(0, 0.01, n)
    for k, name in enumerate(POSE_CHANNELS):
        columns[name] = pose[:, k]
    params = {
        "pattern": pattern,
        "center_m": center.tolist(),
        "rotation_deg": float(np.rad2deg(theta)),
        "lid_z_m": float(lid_z),
        "corner_radius_mm": float(radius),
        "trace_seconds": float(trace_s),
        "tremor_rms_mm": float(tremor_mm),
        "clockwise": clockwise,
        "frames": int(n),
        "ik_max_error_mm": float(ik_err.max() * 1e3),
    }
    return Demonstration(pattern, columns, params)


_GRAVITY_MODEL: list[Any] = []


def _teaching_currents(q: np.ndarray, q_dot: np.ndarray) -> np.ndarray:
    """Gravity-compensation current (MuJoCo model of the same URDF) + brake current."""
    import mujoco

    if not _GRAVITY_MODEL:
        m = mujoco.MjModel.from_xml_string(urdf_text())
        _GRAVITY_MODEL.extend([m, mujoco.MjData(m)])
    m, d = _GRAVITY_MODEL
    tau = np.empty_like(q)
    for i in range(len(q)):
        d.qpos[:] = q[i]
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        tau[i] = d.qfrc_bias
    gains = np.array([motor(j).kt * motor(j).gear_ratio for j in range(N_JOINTS)])
    return tau / gains + brake_current(q_dot, BRAKE_CURRENTS)


# ------------------------------------------------------------------------ files


def write_demo_csv(columns: dict[str, np.ndarray], path: str | Path) -> Path:
    """Write a demonstration's columns (:data:`CSV_COLUMNS` order first) atomically."""
    import pandas as pd

    names = [c for c in CSV_COLUMNS if c in columns] + [c for c in columns if c not in CSV_COLUMNS]
    df = pd.DataFrame({c: columns[c] for c in names})
    with atomic_path(path) as tmp:
        df.to_csv(tmp, index=False, float_format="%.7g")
    return Path(path)


def read_demo_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Read a demonstration CSV into column arrays (float64; ``frame`` int64).

    Raises
    ------
    FormatError
        Missing required columns (:data:`REQUIRED_COLUMNS`), non-numeric or missing cells,
        or timestamps that do not increase.
    """
    import pandas as pd

    path = Path(path)
    if not path.is_file():
        raise FormatError(f"{path}: no such demonstration CSV")
    try:
        df = pd.read_csv(path)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise FormatError(f"{path}: not a readable CSV file ({exc})") from None
    df.columns = [str(c).strip() for c in df.columns]
    missing = [c for c in REQUIRED_COLUMNS if c not in df.columns]
    if missing:
        raise FormatError(
            f"{path}: missing column(s) {missing}; a demonstration needs {list(REQUIRED_COLUMNS)} "
            f"(seed 004 layout: {CSV_COLUMNS[:3]}...); the file has {list(df.columns)}"
        )
    if len(df) < 2:
        raise FormatError(f"{path}: needs at least 2 data rows, has {len(df)}")
    out: dict[str, np.ndarray] = {}
    for c in df.columns:
        v = pd.to_numeric(df[c], errors="coerce").to_numpy(dtype=float)
        if not np.isfinite(v).all():
            row = int(np.flatnonzero(~np.isfinite(v))[0])
            raise FormatError(
                f"{path}: column {c!r}, data row {row + 1}: {df[c].iloc[row]!r} is not a finite number"
            )
        out[c] = v.astype(np.int64) if c == "frame" else v
    if (np.diff(out["timestamp"]) <= 0).any():
        row = int(np.flatnonzero(np.diff(out["timestamp"]) <= 0)[0]) + 2
        raise FormatError(f"{path}: column 'timestamp', data row {row}: timestamps must increase")
    return out


def _demo_rng(seed: int, pattern: str, k: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), PATTERNS.index(pattern), int(k)])


def record_demonstrations(
    cfg: TeachConfig, out: str | Path, *, progress: bool = False
) -> list[Path]:
    """Simulate and write ``cfg.n_per_class`` demonstrations of each pattern into ``out``.

    Each demonstration ``k`` of a pattern draws from its own seed ``(cfg.seed, pattern, k)``,
    so adding demonstrations never changes the earlier ones. Writes the raw recording
    (``*_raw.csv``), the trimmed file and ``demonstrations.json``.

    Returns
    -------
    list of Path
        The trimmed CSV files.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    arm = load_arm()
    jobs = [(p, k) for p in cfg.patterns for k in range(cfg.n_per_class)]
    files, entries = [], []
    bar = _progress(progress, len(jobs))
    with bar as b:
        task = b.add_task("teach record", total=len(jobs)) if b else None
        for pattern, k in jobs:
            demo = simulate_demonstration(pattern, _demo_rng(cfg.seed, pattern, k), cfg, arm)
            stem = f"{pattern}_{k:03d}"
            write_demo_csv(demo.columns, out / f"{stem}_raw.csv")
            trimmed = trim_table(demo.columns)
            files.append(write_demo_csv(trimmed, out / f"{stem}.csv"))
            entries.append(
                {
                    "file": f"{stem}.csv",
                    "raw_file": f"{stem}_raw.csv",
                    "trimmed_frames": len(trimmed["timestamp"]),
                    "trimmed_seconds": float(trimmed["timestamp"][-1]),
                    **demo.params,
                }
            )
            if b:
                b.advance(task)
    write_json(out / MANIFEST, {"config": cfg.to_dict(), "demonstrations": entries})
    return files


def _progress(enabled: bool, total: int):
    import contextlib

    if not enabled:
        return contextlib.nullcontext()
    from rich.console import Console
    from rich.progress import Progress

    return Progress(console=Console(stderr=True))


_NAME = re.compile(r"(?P<label>[A-Za-z]+)[_-]?(?P<index>\d*)(?:_raw)?\.csv")


def demonstration_files(path: str | Path) -> list[Path]:
    """The demonstration CSVs of a folder: trimmed files, or the ``*_raw.csv`` ones if the
    folder has only raw recordings; a single file is returned as is."""
    path = Path(path)
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise FormatError(f"{path}: no such file or folder of demonstration CSVs")
    csvs = sorted(p for p in path.glob("*.csv"))
    clean = [p for p in csvs if not p.name.endswith("_raw.csv")]
    files = clean or csvs
    if not files:
        raise FormatError(f"{path}: no *.csv demonstrations in this folder")
    return files


def read_demonstrations(
    path: str | Path,
    *,
    length: int = SERIES_LENGTH,
    threshold: float = Z_THRESHOLD,
    buffer: int = TRIM_BUFFER,
    class_names: Sequence[str] | None = None,
) -> Dataset:
    """Read demonstration CSVs into a Dataset of pose series, one per demonstration.

    Each file is trimmed (first ``z < threshold`` minus ``buffer`` frames; a trimmed file is
    unchanged by this), its pose columns become a ``(6, L)`` series with unwrapped angles,
    fixed to ``length`` steps (truncated, or padded with the last value). The label is the
    file name up to its number (``circle_003.csv`` -> ``circle``); the group is the file
    stem, the demonstration id that augmented copies keep.

    Parameters
    ----------
    path : path-like
        A folder (see :func:`demonstration_files`) or one CSV file.
    length : int, default=500
    threshold : float, default=0.20
    buffer : int, default=10
    class_names : sequence of str, optional
        Class order; default seed 004's (rectangle, triangle, circle) when the labels are
        among them, else sorted.

    Returns
    -------
    Dataset
        ``X`` (n, 6, length) float32 in m / rad; ``lengths`` the trimmed lengths;
        ``groups`` the demonstration ids; ``sample_rate`` from the timestamps.
    """
    files = demonstration_files(path)
    series, labels, groups, lengths, rates = [], [], [], [], []
    for f in files:
        m = _NAME.fullmatch(f.name)
        if m is None:
            raise FormatError(
                f"{f}: cannot read the pattern from the file name; expected <pattern>_<k>.csv "
                "such as circle_003.csv"
            )
        table = read_demo_csv(f)
        try:
            table = trim_table(table, threshold, buffer)
        except DataError as exc:
            raise FormatError(f"{f}: {exc}") from None
        X = pose_series(table)
        series.append(fix_length(X, length))
        lengths.append(X.shape[1])
        labels.append(m.group("label").lower())
        groups.append(f.name.removesuffix(".csv").removesuffix("_raw"))
        if len(table["timestamp"]) > 1:
            rates.append(1.0 / np.median(np.diff(table["timestamp"])))
    found = sorted(set(labels))
    if class_names is None:
        class_names = [p for p in PATTERNS if p in found] if set(found) <= set(PATTERNS) else found
    class_names = list(class_names)
    unknown = sorted(set(labels) - set(class_names))
    if unknown:
        raise FormatError(f"{path}: labels {unknown} are not in class_names {class_names}")
    y = np.array([class_names.index(label) for label in labels], dtype=np.int64)
    return Dataset(
        X=np.stack(series),
        y=y,
        class_names=class_names,
        groups=np.array(groups),
        lengths=np.array(lengths),
        channel_names=POSE_CHANNELS,
        channel_units=POSE_UNITS,
        sample_rate=float(np.median(rates)) if rates else None,
        meta={
            "name": Path(path).name or "teach",
            "task": "teach",
            "source": str(path),
            "files": [f.name for f in files],
            "preprocess": {"threshold_m": threshold, "buffer_frames": buffer, "length": length},
        },
    )


def read_manifest(path: str | Path) -> dict[str, Any]:
    """The ``demonstrations.json`` a recording folder holds."""
    p = Path(path) / MANIFEST
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise FormatError(f"{p}: no manifest (not written by `assemblykit teach record`)") from None


__all__ = [
    "CSV_COLUMNS",
    "Demonstration",
    "JOINT_COLUMNS",
    "PATTERNS",
    "REQUIRED_COLUMNS",
    "TeachConfig",
    "demonstration_files",
    "read_demo_csv",
    "read_demonstrations",
    "read_manifest",
    "record_demonstrations",
    "simulate_demonstration",
    "template_outline",
    "template_path",
    "write_demo_csv",
]

"""Export recorded demonstrations to the LeRobot dataset layout, format v3.0.

The layout LeRobot's ``LeRobotDataset`` (codebase v3.0) reads, written with pyarrow::

    meta/info.json                               codebase_version "v3.0", fps, features, paths
    meta/stats.json                              per feature: min, max, mean, std, count
    meta/tasks.parquet                           task_index, indexed by the task string
    meta/episodes/chunk-000/file-000.parquet     one row per episode: episode_index, tasks,
                                                 length, data/chunk_index, data/file_index,
                                                 dataset_from_index, dataset_to_index,
                                                 meta/episodes/chunk_index, .../file_index,
                                                 stats/<feature>/<stat>
    data/chunk-000/file-000.parquet              one row per frame, every episode

Frame columns: ``observation.state`` (6 joint angles, rad), ``observation.velocity`` (rad/s),
``observation.current`` (A), ``observation.ee_pose`` (x, y, z, roll, pitch, yaw in m and
rad), ``action`` (the joint angles commanded next: the following frame's recorded angles,
the last frame repeating itself), and LeRobot's default ``timestamp``, ``frame_index``,
``episode_index``, ``index``, ``task_index`` (``timestamp = frame_index / fps``). Vector features are fixed-size lists of
float32 (Hugging Face ``Sequence(length=6)``). One episode per demonstration; its task is
``"trace the <pattern> template"``. Only data files: no videos (``video_path`` null), all in
one chunk and file (a teaching session is far below LeRobot's 100 MB file size).

:func:`read_lerobot` reads such a folder back with plain pyarrow.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from assemblykit._io import atomic_path, write_json
from assemblykit.errors import FormatError

CODEBASE_VERSION = "v3.0"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
TASKS_PATH = "meta/tasks.parquet"
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
CHUNKS_SIZE = 1000
DATA_FILES_SIZE_IN_MB = 100
VIDEO_FILES_SIZE_IN_MB = 500
_JOINTS = [f"joint{i}" for i in range(1, 7)]
_POSE = ["x", "y", "z", "roll", "pitch", "yaw"]
VECTOR_FEATURES = {
    "observation.state": _JOINTS,
    "observation.velocity": _JOINTS,
    "observation.current": _JOINTS,
    "observation.ee_pose": _POSE,
    "action": _JOINTS,
}
DEFAULT_FEATURES = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}


def _pa():
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ModuleNotFoundError:  # pragma: no cover - pyarrow is a dependency
        raise FormatError("the LeRobot export needs pyarrow (pip install 'pyarrow>=15')") from None
    return pa, pq


def _episode_frames(table: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    from assemblykit.teach.demonstrations import JOINT_COLUMNS
    from assemblykit.teach.motor import rpm_to_rad_s

    missing = [c for c in JOINT_COLUMNS["rad"] + _POSE if c not in table]
    if missing:
        raise FormatError(
            f"a LeRobot episode needs joint angles and the tcp pose; missing {missing}"
        )
    n = len(table["timestamp"])
    q = np.column_stack([table[c] for c in JOINT_COLUMNS["rad"]])

    def cols(names: list[str], convert=lambda v: v) -> np.ndarray:
        if all(c in table for c in names):
            return np.column_stack([convert(table[c]) for c in names])
        return np.zeros((n, 6))

    return {
        "observation.state": q,
        "observation.velocity": cols(JOINT_COLUMNS["rpm"], rpm_to_rad_s),
        "observation.current": cols(JOINT_COLUMNS["current"]),
        "observation.ee_pose": np.column_stack([table[c] for c in _POSE]),
        "action": np.vstack([q[1:], q[-1:]]),
        "timestamp": np.asarray(table["timestamp"], dtype=float),
    }


def _stats(x: np.ndarray) -> dict[str, list[float]]:
    x = np.asarray(x, dtype=np.float64).reshape(len(x), -1)
    return {
        "min": x.min(axis=0).tolist(),
        "max": x.max(axis=0).tolist(),
        "mean": x.mean(axis=0).tolist(),
        "std": x.std(axis=0).tolist(),
        "count": [len(x)],
    }


def export_lerobot(
    source: str | Path,
    out: str | Path,
    *,
    robot_type: str = "teach_arm",
    fps: int | None = None,
) -> Path:
    """Write the demonstrations of ``source`` (a folder or one CSV) as a LeRobot v3.0
    dataset in ``out`` (which must not exist or be empty).

    Returns
    -------
    Path
        ``out``.
    """
    import pandas as pd

    from assemblykit.teach.demonstrations import _NAME, demonstration_files, read_demo_csv

    pa, pq = _pa()
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise FormatError(
            f"{out}: exists and is not empty; give a new folder for the LeRobot dataset"
        )
    files = demonstration_files(source)
    episodes, tasks = [], []
    for f in files:
        m = _NAME.fullmatch(f.name)
        pattern = m.group("label").lower() if m else f.stem
        task = f"trace the {pattern} template"
        if task not in tasks:
            tasks.append(task)
        episodes.append((f, task, _episode_frames(read_demo_csv(f))))
    if fps is None:
        dts = np.concatenate([np.diff(e[2]["timestamp"]) for e in episodes])
        fps = int(round(1.0 / float(np.median(dts))))
    columns: dict[str, list[np.ndarray]] = {k: [] for k in VECTOR_FEATURES}
    scalars: dict[str, list[np.ndarray]] = {k: [] for k in DEFAULT_FEATURES}
    ep_rows: list[dict[str, Any]] = []
    start = 0
    for e, (_f, task, frames) in enumerate(episodes):
        n = len(frames["timestamp"])
        for k in VECTOR_FEATURES:
            columns[k].append(frames[k].astype(np.float32))
        # LeRobot checks timestamps against frame_index / fps (tolerance 1e-4 s): the
        # recording's sub-millisecond timer jitter is not carried over
        scalars["timestamp"].append((np.arange(n) / fps).astype(np.float32))
        scalars["frame_index"].append(np.arange(n, dtype=np.int64))
        scalars["episode_index"].append(np.full(n, e, dtype=np.int64))
        scalars["index"].append(np.arange(start, start + n, dtype=np.int64))
        scalars["task_index"].append(np.full(n, tasks.index(task), dtype=np.int64))
        row: dict[str, Any] = {
            "episode_index": e,
            "tasks": [task],
            "length": n,
            "data/chunk_index": 0,
            "data/file_index": 0,
            "dataset_from_index": start,
            "dataset_to_index": start + n,
            "meta/episodes/chunk_index": 0,
            "meta/episodes/file_index": 0,
        }
        for k in VECTOR_FEATURES:
            for stat, v in _stats(frames[k]).items():
                row[f"stats/{k}/{stat}"] = v
        for k in DEFAULT_FEATURES:
            for stat, v in _stats(scalars[k][-1]).items():
                row[f"stats/{k}/{stat}"] = v
        ep_rows.append(row)
        start += n
    arrays = {}
    for k in VECTOR_FEATURES:
        flat = np.concatenate(columns[k])
        arrays[k] = pa.FixedSizeListArray.from_arrays(pa.array(flat.ravel(), pa.float32()), 6)
    for k in DEFAULT_FEATURES:
        arrays[k] = pa.array(np.concatenate(scalars[k]))
    data = pa.table(arrays)
    features = {
        k: {"dtype": "float32", "shape": [6], "names": names}
        for k, names in VECTOR_FEATURES.items()
    } | DEFAULT_FEATURES
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": robot_type,
        "total_episodes": len(episodes),
        "total_frames": int(start),
        "total_tasks": len(tasks),
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB,
        "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB,
        "fps": int(fps),
        "splits": {"train": f"0:{len(episodes)}"},
        "data_path": DATA_PATH,
        "video_path": None,
        "features": features,
    }
    stats = {k: _stats(np.concatenate(columns[k])) for k in VECTOR_FEATURES}
    stats |= {k: _stats(np.concatenate(scalars[k])) for k in DEFAULT_FEATURES}
    out.mkdir(parents=True, exist_ok=True)
    _write_parquet(pq, data, out / DATA_PATH.format(chunk_index=0, file_index=0))
    _write_parquet(
        pq, pa.Table.from_pylist(ep_rows), out / EPISODES_PATH.format(chunk_index=0, file_index=0)
    )
    # LeRobot keeps tasks as a pandas frame indexed by the task string
    task_df = pd.DataFrame(
        {"task_index": np.arange(len(tasks), dtype=np.int64)}, index=pd.Index(tasks, name="task")
    )
    _write_parquet(pq, pa.Table.from_pandas(task_df), out / TASKS_PATH)
    write_json(out / STATS_PATH, stats)
    write_json(out / INFO_PATH, info)
    return out


def _write_parquet(pq, table, path: Path) -> None:
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)


def read_lerobot(root: str | Path) -> dict[str, Any]:
    """Read a LeRobot v3.0 dataset folder with plain pyarrow.

    Returns
    -------
    dict
        ``info`` (dict), ``stats`` (dict), ``tasks`` / ``episodes`` / ``data``
        (pyarrow Tables; ``data`` concatenates every data file in path order).
    """
    pa, pq = _pa()
    root = Path(root)
    try:
        info = json.loads((root / INFO_PATH).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise FormatError(f"{root}: no {INFO_PATH}; not a LeRobot dataset") from None
    if info.get("codebase_version") != CODEBASE_VERSION:
        raise FormatError(
            f"{root / INFO_PATH}: codebase_version {info.get('codebase_version')!r}, expected {CODEBASE_VERSION!r}"
        )
    data_files = sorted((root / "data").glob("chunk-*/file-*.parquet"))
    ep_files = sorted((root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
    if not data_files or not ep_files:
        raise FormatError(f"{root}: no data or episode parquet files")
    stats_path = root / STATS_PATH
    return {
        "info": info,
        "stats": json.loads(stats_path.read_text(encoding="utf-8")) if stats_path.exists() else {},
        "tasks": pq.read_table(root / TASKS_PATH),
        "episodes": pa.concat_tables([pq.read_table(p) for p in ep_files]),
        "data": pa.concat_tables([pq.read_table(p) for p in data_files]),
    }


__all__ = ["CODEBASE_VERSION", "VECTOR_FEATURES", "export_lerobot", "read_lerobot"]

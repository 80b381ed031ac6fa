"""Run many simulated episodes: in this process, a process pool or a Ray cluster.

:func:`run_episodes` calls ``fn(params)`` for each item of ``params_list``. ``fn`` must be a
picklable top-level function and take every random seed from ``params`` (never from global
state), so the results are the same whichever process or machine computes them.

With ``out`` each finished episode's :class:`~assemblykit.data.Dataset` is appended under its
key through :class:`~assemblykit.data.DatasetWriter`, always in ``params_list`` order (results
that finish early wait in memory for their predecessors), so the file is identical for any
``workers``. The run is resumable: episodes whose key is already in ``<out>.partial`` (or in
a finished ``out``) are skipped. Results that are not Datasets (trial records) are kept in
a :class:`~assemblykit._resume.Journal` instead (``journal=``).

SIGINT or SIGTERM stops the run cleanly after the episode in progress (with workers: the
episodes already running are finished and kept, the others cancelled): what was appended
stays in the partial file, :class:`~assemblykit._resume.Interrupted` (exit code 130 / 143)
is raised with the message ``interrupted (SIGTERM): N of M episodes done; rerun the same
command to resume`` on stderr, and the next call with the same keys carries on. A second
signal stops at once. A ``KeyboardInterrupt`` raised otherwise keeps the partial file and
propagates.

Example
-------
>>> def episode(p):                       # top level, in an importable module
...     rng = np.random.default_rng(p["seed"])
...     return Dataset(X=rng.normal(size=(1, 1, 50)))
>>> params = [{"seed": s} for s in range(100)]
>>> run_episodes(episode, params, out="data/run.h5", workers=4)
"""

from __future__ import annotations

import multiprocessing
import os
import shutil
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from contextlib import nullcontext
from pathlib import Path
from typing import Any

from assemblykit._cli_help import AUTO_WORKERS, RAY_ADDRESS_HELP, WORKERS_HELP
from assemblykit.errors import ConfigError, DataError

__all__ = [
    "AUTO_WORKERS",
    "RAY_ADDRESS_HELP",
    "WORKERS_HELP",
    "available_cpus",
    "connect_ray",
    "episode_keys",
    "resolve_workers",
    "run_episodes",
    "simulator_versions",
]


def available_cpus() -> int:
    """CPUs this process may run on: its affinity mask (``os.sched_getaffinity``, which
    honours ``taskset`` and container CPU sets) where the OS has one, else ``os.cpu_count()``."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def resolve_workers(workers: int | str | None) -> int:
    """The number of worker processes ``workers`` asks for.

    Parameters
    ----------
    workers : int, "auto", None or a decimal string
        ``"auto"`` or ``None``: :func:`available_cpus`; an int >= 1 (or its decimal
        string, as a command line gives it): that many.

    Returns
    -------
    int
        >= 1.

    Raises
    ------
    ConfigError
        Anything else (0, negative numbers, bools, floats, other strings).

    Examples
    --------
    >>> resolve_workers(3)
    3
    >>> resolve_workers("auto") == available_cpus()
    True
    """
    if workers is None:
        return available_cpus()
    if isinstance(workers, str):
        text = workers.strip().lower()
        if text == AUTO_WORKERS:
            return available_cpus()
        if text.isdigit() and int(text) >= 1:
            return int(text)
    elif isinstance(workers, int) and not isinstance(workers, bool) and workers >= 1:
        return int(workers)
    raise ConfigError(
        f"workers must be 'auto' (one per CPU: {available_cpus()} here) or an int >= 1, "
        f"got {workers!r}"
    )


def simulator_versions() -> dict[str, str]:
    """Versions of the simulator the twins run on, for the journal keys of runs that step a
    twin live (``assemble``, ``faults``): MuJoCo 4.1.0 and 4.2.0 simulate the same episode to
    other taxel values, images and even targets, so a run interrupted under one and resumed
    under the other would mix the two; with the version in the key it starts anew."""
    import mujoco

    return {"mujoco": str(mujoco.__version__)}


def episode_keys(n: int, prefix: str = "ep") -> list[str]:
    """Default episode keys ``ep000000``, ``ep000001``, ..."""
    return [f"{prefix}{i:06d}" for i in range(n)]


def _progress(enabled: bool, total: int, done: int, description: str):
    if not enabled:
        return None, None
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    prog = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        transient=False,
    )
    task = prog.add_task(description, total=total, completed=done)
    return prog, task


def _open_writer(out: Path, template: Any):
    """A resuming DatasetWriter on ``out`` (a finished ``out`` is resumed, not overwritten)."""
    from assemblykit.data import Dataset, DatasetWriter, load_dataset

    partial = out.with_name(out.name + ".partial")
    if out.exists() and not partial.exists():
        shutil.copy2(out, partial)
    if template is None:
        if not partial.exists():
            return None
        template = load_dataset(partial)
    if not isinstance(template, Dataset):
        raise DataError(f"template must be a Dataset, got {type(template).__name__}")
    return DatasetWriter(out, template, resume_key=simulator_versions())


def run_episodes(
    fn: Callable[[Any], Any],
    params_list: Sequence[Any] | Iterable[Any],
    *,
    out: str | Path | None = None,
    template: Any = None,
    keys: Sequence[str] | None = None,
    workers: int | str | None = 1,
    ray_address: str | None = None,
    progress: bool = True,
    description: str = "episodes",
    keep_results: bool = True,
    journal: Any = None,
    isolate: bool = False,
) -> list[Any]:
    """Run ``fn(params)`` for every ``params``; optionally record each result to HDF5.

    Parameters
    ----------
    fn : callable
        Picklable top-level function ``params -> result``; with ``out`` the result must be a
        :class:`~assemblykit.data.Dataset` (one episode's samples).
    params_list : sequence
        One item per episode, carrying its seed.
    out : path, optional
        HDF5 file written through :class:`~assemblykit.data.DatasetWriter` (``.partial``
        until every episode is in).
    template : Dataset, optional
        Header of ``out`` (names, units, meta); default: the partial file's header when
        resuming, else the first episode's result.
    keys : sequence of str, optional
        One unique key per episode (default ``ep000000``...). Resuming matches on keys.
    workers : int or "auto", default 1
        Processes (``ProcessPoolExecutor`` with the "spawn" start method, safe with MuJoCo
        and threads), through :func:`resolve_workers` (``"auto"``: one per CPU); 1 runs in
        this process. The results do not depend on it.
    ray_address : str, optional
        Run one Ray task per episode on the cluster at this address instead (``"auto"``,
        ``"HOST:PORT"``, ``"ray://HOST:10001"``, ``"local"``: see :func:`connect_ray`);
        ``workers`` is then ignored. Needs ``pip install 'assemblykit[ray]'``.
    progress : bool, default True
        Show a rich progress bar.
    description : str
        Label of the progress bar.
    keep_results : bool, default True
        Return the results; ``False`` drops each one once it is written to ``out`` (long
        runs whose data live in the file), and the list holds ``None``.
    journal : assemblykit._resume.Journal, optional
        Keep each result (JSON with arrays) in this journal under its key as it finishes;
        keys already in it are not run again and their recorded results are returned.
    isolate : bool, default False
        Never run ``fn`` in this process: with one worker, a spawned one-process pool (for
        episodes that render: EGL must not start in a process that imports torch later).

    Returns
    -------
    list
        ``fn``'s results in ``params_list`` order; ``None`` for episodes skipped because
        ``out`` already held them (load the file for the whole dataset); the recorded
        result for those a ``journal`` held.

    Raises
    ------
    assemblykit._resume.Interrupted
        SIGINT/SIGTERM arrived; finished episodes are kept.
    """
    from assemblykit._resume import interruptible

    params = list(params_list)
    n = len(params)
    keys = episode_keys(n) if keys is None else [str(k) for k in keys]
    if len(keys) != n:
        raise ConfigError(f"run_episodes: {len(keys)} keys for {n} params")
    if len(set(keys)) != n:
        raise ConfigError("run_episodes: keys must be unique")
    try:
        workers = resolve_workers(workers)
    except ConfigError as exc:
        raise ConfigError(f"run_episodes: {exc}") from None

    if journal is not None and out is not None:
        raise ConfigError("run_episodes: give out (Dataset results) or journal, not both")
    out_path = Path(out) if out is not None else None
    writer = _open_writer(out_path, template) if out_path is not None else None
    done_keys = set(writer.done_keys) if writer is not None else set()
    results: list[Any] = [None] * n
    if journal is not None:
        for i in range(n):
            if keys[i] in journal and keys[i] not in done_keys:
                results[i] = journal.get(keys[i])
                done_keys.add(keys[i])
    todo = [i for i in range(n) if keys[i] not in done_keys]
    state = {"writer": writer, "next": 0}
    ready: dict[int, Any] = {}

    def flush() -> None:
        # Append in params order so the file does not depend on which worker finished first.
        while state["next"] < len(todo) and todo[state["next"]] in ready:
            i = todo[state["next"]]
            res = ready.pop(i)
            if out_path is not None:
                from assemblykit.data import Dataset, DatasetWriter

                if not isinstance(res, Dataset):
                    raise DataError(
                        f"episode {keys[i]!r}: fn returned {type(res).__name__}; recording to "
                        "out needs a Dataset"
                    )
                if state["writer"] is None:
                    state["writer"] = DatasetWriter(out_path, res, resume_key=simulator_versions())
                state["writer"].append(res, key=keys[i])
            state["next"] += 1
            if journal is not None:
                journal.record(keys[i], res)  # steps the guard: may raise Interrupted
            else:
                guard.step()  # may raise Interrupted

    def finished(i: int, res: Any) -> None:
        if keep_results or out_path is None:
            results[i] = res
        ready[i] = res
        flush()

    prog, task = _progress(progress, n, n - len(todo), description)
    ok = False
    guard = interruptible(total=n, done=n - len(todo), what="episodes")
    if journal is not None:
        guard = journal.interruptible()
        if guard.total is None:  # the journal's own total is the whole run's
            guard.total = n
    # Nothing is kept without out or journal: then signals keep their usual effect.
    keeps = out_path is not None or journal is not None
    try:
        with guard if keeps else nullcontext(), prog if prog is not None else nullcontext():
            advance = (lambda: prog.advance(task)) if prog is not None else (lambda: None)
            if ray_address is not None:
                _run_ray(fn, params, todo, ray_address, finished, advance)
            elif (workers == 1 or len(todo) <= 1) and not (isolate and todo):
                for i in todo:
                    finished(i, fn(params[i]))
                    advance()
            else:
                _run_pool(fn, params, todo, workers, finished, advance, keeps)
        ok = True
    finally:
        w = state["writer"]
        if w is not None:
            if ok:
                w.close(finalize=True)
            else:
                w.close(finalize=False)  # keep the partial file; a rerun resumes it
    return results


def _watch_parent(parent: int, interval: float = 0.2) -> None:
    import time

    while True:
        time.sleep(interval)
        if os.getppid() != parent:  # reparented: the parent was killed (SIGKILL, OOM)
            os._exit(1)


def _worker_init(parent: int, graceful: bool) -> None:
    """Set up a pool worker: end it when the parent dies; with ``graceful`` leave
    SIGINT/SIGTERM to the parent.

    Ctrl-C in a terminal (or a SIGTERM to the process group) reaches every process: the
    workers leave it to the parent, which lets the running episodes finish, keeps them and
    stops cleanly. A parent killed outright cannot shut its pool down, and its workers
    would wait for work forever (holding its stdout and stderr open): they watch it.
    """
    import signal
    import threading

    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()
    if graceful:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)


def _run_pool(fn, params, todo, workers, finished, advance, graceful: bool) -> None:
    from assemblykit._resume import Interrupted

    ctx = multiprocessing.get_context("spawn")
    ex = ProcessPoolExecutor(
        max_workers=min(workers, len(todo)),
        mp_context=ctx,
        initializer=_worker_init,
        initargs=(os.getpid(), graceful),
    )
    stop: Interrupted | None = None
    try:
        futures = {ex.submit(fn, params[i]): i for i in todo}
        pending = set(futures)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in sorted(done, key=lambda f: futures[f]):
                if fut.cancelled():
                    continue
                try:
                    finished(futures[fut], fut.result())
                except Interrupted as exc:  # keep what is running, start nothing new
                    stop = stop or exc
                    for f in pending:
                        f.cancel()
                advance()
    except BaseException:
        # A stop at once (the second signal) or an error: nothing more will be kept, so end
        # the running workers too. They ignore SIGTERM (graceful), and without this the
        # interpreter's exit would join the pool and wait for their units to finish.
        procs = list((getattr(ex, "_processes", None) or {}).values())
        ex.shutdown(wait=False, cancel_futures=True)
        for proc in procs:
            if proc.is_alive():
                proc.kill()
        for proc in procs:
            proc.join(timeout=10)
        raise
    ex.shutdown(wait=True)
    if stop is not None:  # the running units finished and were kept
        raise stop


def connect_ray(address: str) -> Any:
    """Import Ray and connect this process to the cluster at ``address``; the ``ray`` module.

    ``address`` is handed to ``ray.init`` unchanged: ``"auto"`` joins the cluster this
    machine belongs to (``ray start``; an error if there is none), ``"HOST:PORT"`` the
    cluster with that head, ``"ray://HOST:10001"`` one reached through Ray Client, and
    ``"local"`` starts a new one-machine Ray for this process (stopped when it exits). A Ray
    this process already initialised (``ray.init`` called by the caller) is used as it is,
    whatever ``address`` says.

    Raises
    ------
    ConfigError
        Ray is not installed, ``address`` is not a non-empty string, or no cluster answers
        at ``address``.
    """
    try:
        import ray
    except ImportError:
        raise ConfigError(
            "--ray-address / ray_address needs Ray, which is not installed: pip install ray "
            "(or pip install 'assemblykit[ray]')"
        ) from None
    if not isinstance(address, str) or not address.strip():
        raise ConfigError(
            f"--ray-address / ray_address must be 'auto', 'local', HOST:PORT or "
            f"ray://HOST:PORT; got {address!r}"
        )
    if not ray.is_initialized():
        try:
            ray.init(address=address.strip(), ignore_reinit_error=True)
        except (ConnectionError, TimeoutError, ValueError) as exc:
            raise ConfigError(
                f"--ray-address {address!r}: no Ray cluster could be reached ({exc}); start "
                "one with `ray start --head` or pass 'local'"
            ) from None
    return ray


def _run_ray(fn, params, todo, address, finished, advance) -> None:
    """One Ray task per unit; results handed to ``finished`` in the order they finish
    (``finished`` restores ``params`` order). On an interruption the tasks not yet done
    are cancelled (Ray cannot tell the running ones from the queued ones), so only the
    units already finished are kept."""
    ray = connect_ray(address)
    remote = ray.remote(fn)
    refs = {remote.remote(params[i]): i for i in todo}
    pending = list(refs)
    try:
        while pending:
            # a timeout, so that SIGINT/SIGTERM handlers run while every task is busy
            done, pending = ray.wait(pending, num_returns=1, timeout=0.5)
            for ref in done:
                finished(refs[ref], ray.get(ref))
                advance()
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise

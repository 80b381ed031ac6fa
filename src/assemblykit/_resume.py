"""Interrupted work: a journal of finished units and a clean stop on SIGINT / SIGTERM.

A long command (``simulate``, ``bench``, ``tune``, ``assemble``) is a list of units
(episodes, fits, trials). Each finished unit is kept on disk as soon as it ends, so
rerunning the same command skips it and ends with the same results as a run that was
never interrupted (every unit takes its seeds from its own parameters).

:class:`Journal` keeps the units' results in ``RUN_DIR/journal.jsonl`` (JSON lines: a
header with the run's configuration key, then one line per unit, written and fsync'ed
whole; a line torn by a kill is detected, having no final newline or not parsing, and
dropped when the journal is opened again). Arrays round-trip exactly (dtype and shape
kept), floats exactly (shortest repr), NaN and inf included; tuples come back as lists.

:func:`interruptible` (also :meth:`Journal.interruptible`) turns the first SIGINT or SIGTERM
into a stop after the current unit: the unit's ``record``/``step`` raises
:class:`Interrupted`, which prints ``interrupted (SIGTERM): N of M fits done; rerun the
same command to resume`` on stderr and ends the program with exit code 130 (SIGINT) or 143
(SIGTERM), without a traceback. A second signal stops at once (the unit in progress is
lost, the finished ones are kept). A signal that comes after the last unit, while the
run writes its outputs, is sent again once the guard is left (``late="redeliver"``, the
default: as if there had been no guard) or, for a guard around a whole command
(``late="complete"``), lets the outputs finish and then ends the run the same way, the
message saying the run is complete.

Adopting it in a runner::

    journal = Journal(run_dir, key=config_key(cfg.to_dict()), total=len(units), what="trials")
    with journal.interruptible():
        for uid, params in units:
            if uid in journal:
                result = journal.get(uid)
            else:
                result = run_unit(params)
                journal.record(uid, result)  # raises Interrupted here once a signal came
            ...
    journal.finish()

Units run through :func:`assemblykit.sim.record.run_episodes` need one argument:
``run_episodes(fn, params, keys=ids, journal=journal)`` skips the ids the journal holds
(returning their recorded results in place), records each new result and stops cleanly.
:func:`find_unfinished` finds an interrupted run directory to resume.

Test hook: with the environment variable ``AK_TEST_STOP_AFTER=N`` the process sends itself
SIGTERM (``AK_TEST_STOP_SIGNAL=INT`` for SIGINT) right after the N-th unit finished inside
the outermost guard (units replayed from a journal do not count), through the real
signal handler: tests interrupt a run after a known number of units without racing a
sleep.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from assemblykit.errors import ConfigError, FormatError

__all__ = [
    "ENV_STOP_AFTER",
    "ENV_STOP_SIGNAL",
    "Interrupted",
    "Journal",
    "StopGuard",
    "config_key",
    "content_digest",
    "find_unfinished",
    "interruptible",
    "read_journal_key",
    "rekey_journal",
]

ENV_STOP_AFTER = "AK_TEST_STOP_AFTER"
ENV_STOP_SIGNAL = "AK_TEST_STOP_SIGNAL"
JOURNAL_NAME = "journal.jsonl"
JOURNAL_VERSION = 1
_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(SystemExit):
    """A run stopped by SIGINT/SIGTERM; its finished units are kept on disk.

    A :class:`SystemExit` with code ``128 + signal`` (130 for SIGINT, 143 for SIGTERM), so
    that ``except Exception`` handlers let it through and the program ends with that code
    and no traceback. Library callers catch it by name.

    Attributes
    ----------
    signum : int
    done, total : int or None
        Finished units (kept) and all units of the run.
    what : str
        What a unit is ("episodes", "fits", "trials").
    complete : bool
        The signal came after the last unit: every output is written, nothing to resume.
    """

    def __init__(self, signum: int, done: int | None, total: int | None, what: str = "units"):
        super().__init__(128 + int(signum))
        self.signum = int(signum)
        self.done = done
        self.total = total
        self.what = what
        self.reported = False
        self.complete = False  # True: the signal came after the run's last unit

    def __str__(self) -> str:
        name = signal.Signals(self.signum).name
        if self.complete:
            return f"interrupted ({name}) after the last unit: the run is complete"
        if self.done is None:
            count = f"finished {self.what} kept"
        elif self.total is None:
            count = f"{self.done} {self.what} done"
        else:
            count = f"{self.done} of {self.total} {self.what} done"
        return f"interrupted ({name}): {count}; rerun the same command to resume"


# ---- signal handling ---------------------------------------------------------------------

_STACK: list[StopGuard] = []
_STATE: dict[str, Any] = {"pending": None, "previous": {}, "steps": 0}


def _handler(signum, frame) -> None:
    if _STATE["pending"] is None:
        _STATE["pending"] = signum
        print(
            f"{signal.Signals(signum).name}: stopping after the current unit "
            "(send it again to stop now)",
            file=sys.stderr,
            flush=True,
        )
        return
    guard = _STACK[-1] if _STACK else None
    raise Interrupted(
        signum,
        guard.done if guard else None,
        guard.total if guard else None,
        guard.what if guard else "units",
    )


class StopGuard:
    """Context manager of :func:`interruptible`: SIGINT/SIGTERM -> stop after this unit.

    Guards nest: an inner one (a recorder inside a command that has its own) shares the
    signal state of the outer one; the first to see the stop raises, and the message is
    printed once.

    Parameters
    ----------
    total : int, optional
        Units of the run (for the message).
    done : int or callable, default 0
        Units finished before this guard (an int, counted up by :meth:`step`), or a
        function returning the finished count (e.g. ``len`` of a journal).
    what : str, default "units"
        Name of a unit in the message.
    message : bool, default True
        Print the interruption message on stderr when :class:`Interrupted` leaves the
        guard.
    late : {"redeliver", "complete"}, default "redeliver"
        What a signal that came after the last :meth:`step` (no unit left to stop after)
        does when the outermost guard exits: ``"redeliver"`` sends it again under the
        handlers restored (as if there had been no guard); ``"complete"`` raises
        :class:`Interrupted` with ``complete=True`` (for a guard around a whole command
        whose outputs are all written by then).
    """

    def __init__(
        self,
        *,
        total: int | None = None,
        done: int | Callable[[], int] = 0,
        what: str = "units",
        message: bool = True,
        late: str = "redeliver",
    ):
        if late not in ("redeliver", "complete"):
            raise ValueError(f"late must be 'redeliver' or 'complete', got {late!r}")
        self.total = total
        self._done = done
        self.what = what
        self.message = message
        self.late = late
        self._installed = False

    @property
    def done(self) -> int:
        return int(self._done()) if callable(self._done) else int(self._done)

    @property
    def stop_requested(self) -> bool:
        """True once SIGINT/SIGTERM arrived (the run stops at the next :meth:`step`)."""
        return _STATE["pending"] is not None

    def __enter__(self) -> StopGuard:
        if not _STACK:
            _STATE["steps"] = 0  # the test hook counts the units of this run
        if not _STACK and threading.current_thread() is threading.main_thread():
            _STATE["pending"] = None
            _STATE["previous"] = {s: signal.getsignal(s) for s in _SIGNALS}
            for s in _SIGNALS:
                signal.signal(s, _handler)
            self._installed = True
        _STACK.append(self)
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        _STACK.remove(self)
        pending = _STATE["pending"]
        if self._installed:
            for s, h in _STATE["previous"].items():
                signal.signal(s, h if h is not None else signal.SIG_DFL)
            _STATE["previous"] = {}
            _STATE["pending"] = None
        if isinstance(exc, Interrupted) and not exc.reported and self.message:
            exc.done, exc.total = self.done, self.total  # units drained after the stop count
            exc.reported = True
            print(str(exc), file=sys.stderr, flush=True)
        elif exc is None and pending is not None and self._installed:
            if self.late == "redeliver":  # as if no guard had been there
                signal.raise_signal(pending)
                return False
            # the signal came after the last unit: the run finished, then stops as asked
            done = Interrupted(pending, self.done, self.total, self.what)
            done.complete = done.reported = True
            if self.message:
                print(str(done), file=sys.stderr, flush=True)
            raise done
        return False

    def step(self, n: int = 1) -> None:
        """Count ``n`` finished (and saved) units; stop here if a signal arrived."""
        if not callable(self._done):
            self._done += n
        _STATE["steps"] += n
        after = os.environ.get(ENV_STOP_AFTER)
        if after and self in _STACK and _STATE["steps"] >= int(after) and not _STATE["pending"]:
            name = os.environ.get(ENV_STOP_SIGNAL, "TERM").upper().removeprefix("SIG")
            signal.raise_signal(getattr(signal, f"SIG{name}"))  # test hook, see module doc
        self.check()

    def check(self) -> None:
        """Raise :class:`Interrupted` if SIGINT/SIGTERM arrived."""
        signum = _STATE["pending"]
        if signum is not None:
            raise Interrupted(signum, self.done, self.total, self.what)


def interruptible(
    *,
    total: int | None = None,
    done: int | Callable[[], int] = 0,
    what: str = "units",
    message: bool = True,
    late: str = "redeliver",
) -> StopGuard:
    """A :class:`StopGuard`: ``with interruptible(total=n) as guard: ... guard.step()``.

    Outside the main thread no handler can be installed; the guard then only counts.
    """
    return StopGuard(total=total, done=done, what=what, message=message, late=late)


# ---- the journal -------------------------------------------------------------------------


def config_key(obj: Any) -> str:
    """A short stable hash of a JSON-able configuration (sorted keys): which run a
    journal belongs to."""
    text = json.dumps(obj, sort_keys=True, default=_default, allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _default(obj: Any) -> Any:
    import numpy as np

    if isinstance(obj, np.ndarray):
        return {"__ndarray__": obj.tolist(), "dtype": obj.dtype.str, "shape": list(obj.shape)}
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"journal: cannot store a {type(obj).__name__}")


def _hook(d: dict[str, Any]) -> Any:
    if "__ndarray__" in d and "dtype" in d:
        import numpy as np

        return np.array(d["__ndarray__"], dtype=np.dtype(d["dtype"])).reshape(d["shape"])
    return d


def _encode(obj: Any) -> str:
    return json.dumps(obj, default=_default, allow_nan=True, separators=(",", ":"))


class Journal:
    """Finished units of one run, in ``RUN_DIR/journal.jsonl``; see the module docstring.

    Parameters
    ----------
    run_dir : path
        The run's folder (created if missing).
    key : str
        Identifies the run's configuration (:func:`config_key`); a journal with another
        key in ``run_dir`` is a :class:`ConfigError` (another run lives there).
    total : int, optional
        Units of the run (for the message).
    what : str, default "units"
        Name of a unit in messages.
    """

    def __init__(
        self, run_dir: str | Path, *, key: str, total: int | None = None, what: str = "units"
    ):
        self.run_dir = Path(run_dir)
        self.path = self.run_dir / JOURNAL_NAME
        self.key = str(key)
        self.total = total
        self.what = what
        self._done: dict[str, Any] = {}
        self.complete = False
        self.run_dir.mkdir(parents=True, exist_ok=True)
        if self.path.exists():
            self._load()
        else:
            self._append({"journal": JOURNAL_VERSION, "key": self.key, "total": total})

    def _load(self) -> None:
        raw = self.path.read_bytes()
        good = 0  # bytes of whole, parsed lines
        lines = raw.split(b"\n")
        for i, line in enumerate(lines):
            last = i == len(lines) - 1
            if last and line == b"":
                break
            try:
                if last:  # no final newline: torn by a kill
                    raise ValueError("torn line")
                rec = json.loads(line, object_hook=_hook)
            except ValueError:
                if last or all(rest == b"" for rest in lines[i + 1 :]):
                    break  # torn tail: dropped below, its unit is done again
                raise FormatError(f"{self.path}: line {i + 1} is corrupt") from None
            if i == 0:
                if not isinstance(rec, dict) or "journal" not in rec:
                    raise FormatError(f"{self.path}: not an assemblykit journal")
                if rec.get("key") != self.key:
                    raise ConfigError(
                        f"{self.run_dir}: holds a run of another configuration (journal key "
                        f"{rec.get('key')}, this run {self.key}); use another run directory "
                        "or delete it to start again"
                    )
            elif "unit" in rec:
                self._done[str(rec["unit"])] = rec.get("result")
            elif rec.get("complete"):
                self.complete = True
            good += len(line) + 1
        if good == 0:  # even the header was torn
            self.path.unlink()
            self._append({"journal": JOURNAL_VERSION, "key": self.key, "total": self.total})
        elif good < len(raw):
            with open(self.path, "r+b") as fh:
                fh.truncate(good)

    def _append(self, rec: dict[str, Any]) -> None:
        line = (_encode(rec) + "\n").encode()
        with open(self.path, "ab") as fh:
            fh.write(line)
            fh.flush()
            os.fsync(fh.fileno())

    def __contains__(self, unit_id: object) -> bool:
        return str(unit_id) in self._done

    def __len__(self) -> int:
        return len(self._done)

    def done(self) -> dict[str, Any]:
        """``{unit_id: result}`` of the finished units, in the order they were recorded."""
        return dict(self._done)

    def get(self, unit_id: str, default: Any = None) -> Any:
        """The recorded result of ``unit_id`` (``default`` if it is not done)."""
        return self._done.get(str(unit_id), default)

    def record(self, unit_id: str, result: Any) -> None:
        """Keep ``result`` of the finished unit ``unit_id`` on disk, then stop here if
        SIGINT/SIGTERM arrived (raises :class:`Interrupted` inside :meth:`interruptible`).

        ``result`` is JSON with numpy arrays and scalars allowed; NaN and inf allowed.
        """
        uid = str(unit_id)
        line = _encode({"unit": uid, "result": result})  # TypeError before anything is written
        self._done[uid] = json.loads(line, object_hook=_hook)["result"]
        with open(self.path, "ab") as fh:
            fh.write((line + "\n").encode())
            fh.flush()
            os.fsync(fh.fileno())
        if _STACK:
            _STACK[-1].step()

    def interruptible(self, *, message: bool = True, late: str = "redeliver") -> StopGuard:
        """A :class:`StopGuard` whose counts are this journal's."""
        return StopGuard(
            total=self.total, done=lambda: len(self), what=self.what, message=message, late=late
        )

    def finish(self) -> None:
        """Mark the run complete (a later run of the same command starts a new one)."""
        if not self.complete:
            self._append({"complete": True})
            self.complete = True


#: Files of a model directory that no loader reads: its run's reports, figures, tables and
#: configuration records (a tune run directory's ``config.toml`` holds its output root,
#: ``trials.csv`` each trial's wall seconds).
_REPORT_SUFFIXES = frozenset(
    {".md", ".html", ".png", ".gif", ".jpg", ".svg", ".log", ".jsonl", ".csv", ".toml"}
)


def _timeless(doc: Any) -> Any:
    """``doc`` without run timings and where the run was written: keys ``dur`` (skorch's
    epoch seconds), ``seconds``, ``*_seconds`` and ``run_dir``."""
    if isinstance(doc, dict):
        return {
            k: _timeless(v)
            for k, v in doc.items()
            if not (
                k in ("dur", "seconds", "run_dir")
                or (isinstance(k, str) and k.endswith("_seconds"))
            )
        }
    if isinstance(doc, list):
        return [_timeless(v) for v in doc]
    return doc


def content_digest(path: str | Path | None, *, data: bool = False) -> str | None:
    """SHA-256 of a file's bytes, or of a directory's model files; None for None, "" or a
    path that does not exist. Runs that load a model by its path put this in their journal
    key, so a model retrained into the same directory with other weights starts a new run
    instead of resuming the old one with other predictions.

    For a directory: relative names and contents, in name order, of every file but the
    run's reports, figures and records (``.md``, ``.html``, ``.png``, ``.gif``, ``.jpg``,
    ``.svg``, ``.log``, ``.jsonl``, ``.csv``, ``.toml``); a JSON file counts without its
    timings and its own path (keys ``dur``, ``seconds``, ``*_seconds``, ``run_dir``), so a
    retraining (or a ``tune`` into another folder) that gives the same weights and settings
    in another wall time gives the same digest. ``data=True`` (a data folder such as
    teaching CSVs, where every file is data): every file's bytes count, records included.
    """
    if path is None or str(path) == "":
        return None
    root = Path(path)
    if root.is_file():
        with open(root, "rb") as fh:
            return hashlib.file_digest(fh, "sha256").hexdigest()
    if not root.is_dir():
        return None
    h = hashlib.sha256()
    for f in sorted(p for p in root.rglob("*") if p.is_file()):
        if not data and f.suffix.lower() in _REPORT_SUFFIXES:
            continue
        h.update(f.relative_to(root).as_posix().encode() + b"\0")
        if not data and f.suffix.lower() == ".json":
            try:
                doc = json.loads(f.read_text(encoding="utf-8"))
            except (OSError, UnicodeDecodeError, ValueError):
                pass  # not JSON after all: its bytes count
            else:
                text = json.dumps(_timeless(doc), sort_keys=True, allow_nan=True)
                h.update(b"json\0" + hashlib.sha256(text.encode()).digest())
                continue
        with open(f, "rb") as fh:
            h.update(hashlib.file_digest(fh, "sha256").digest())
    return h.hexdigest()


def read_journal_key(run_dir: str | Path) -> str:
    """The configuration key in the header of ``run_dir``'s journal, without opening it
    for writing; a :class:`FormatError` if there is no readable journal header there."""
    path = Path(run_dir) / JOURNAL_NAME
    try:
        with open(path, "rb") as fh:
            head = json.loads(fh.readline())
        if not isinstance(head, dict) or "journal" not in head:
            raise ValueError("no journal header")
        return str(head["key"])
    except (OSError, ValueError, KeyError) as exc:
        raise FormatError(f"{path}: not a readable assemblykit journal ({exc})") from None


def rekey_journal(run_dir: str | Path, old: str, new: str) -> bool:
    """Give ``run_dir``'s journal the key ``new`` if its header holds ``old`` (a key scheme
    changed, the inputs did not: bench's dataset key went from file bytes to content, and
    the same bytes are the same content). The journal is rewritten whole to a temporary
    name, fsync'ed and renamed into place, so a kill leaves the old or the new one. Returns
    whether it was rekeyed (False when there is no journal or its key is not ``old``)."""
    path = Path(run_dir) / JOURNAL_NAME
    try:
        if read_journal_key(run_dir) != old or old == new:
            return False
    except FormatError:
        return False
    raw = path.read_bytes()
    first, _, rest = raw.partition(b"\n")
    head = json.loads(first)
    head["key"] = str(new)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as fh:
            fh.write(json.dumps(head).encode() + b"\n" + rest)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return True


def find_unfinished(root: str | Path, key: str, pattern: str = "*/*") -> Path | None:
    """The newest run directory under ``root`` (``root/<pattern>``) whose journal has
    ``key`` and is not complete; None when there is none."""
    best: tuple[float, Path] | None = None
    for path in Path(root).glob(f"{pattern}/{JOURNAL_NAME}"):
        try:
            with open(path, "rb") as fh:
                head = json.loads(fh.readline())
                if head.get("key") != key:
                    continue
                fh.seek(max(0, path.stat().st_size - 64))
                if b'{"complete":true}' in fh.read():  # always the last line
                    continue
            mtime = path.stat().st_mtime
        except (OSError, ValueError, AttributeError):
            continue
        if best is None or mtime > best[0]:
            best = (mtime, path.parent)
    return best[1] if best else None

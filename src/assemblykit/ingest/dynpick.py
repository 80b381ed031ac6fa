"""Wacoh DynPick 6-axis force sensor: the ASCII frame format, its serial stream and Eq. 1.

Frame format (seed 000 §3.6, Fig. 12), 27 bytes::

    N Fx Fy Fz Mx My Mz CRLF

- ``N``: record number, one ASCII digit ``'0'``..``'9'``, increasing by one and wrapping
  after 9.
- ``Fx``..``Mz``: four hexadecimal digits each, ``0000``..``3FFF`` (14-bit detected value).
- ``CRLF``: ``b"\\r\\n"``.

Detected value to physical load (Eq. 1)::

    load [N or N·m] = (detected [LSB] - zero point [LSB]) / main-axis sensitivity [LSB/N or LSB/(N·m)]

with zero point 8192 ± 655 LSB (nominal 8192; a calibrated sensor's own zero points can be
passed in) and sensitivities 32.800, 32.815, 32.835 LSB/N, 1653.801, 1634.816,
1636.136 LSB/(N·m).

Parsing never crashes on bad input: a line of the wrong length, a record number that is
not a digit, a value that is not hexadecimal or above ``3FFF`` counts as *corrupt* and is
skipped; bytes after the last CRLF are a *truncated* frame. Record-number gaps between
consecutive valid frames count as *dropped* samples (a gap of ten or more frames cannot be
seen in a modulo-10 counter; a corrupt frame's sample is also missing, so it shows up both
as corrupt and as dropped).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from assemblykit.errors import ConfigError, DataError, FormatError

__all__ = [
    "CHANNEL_NAMES",
    "CHANNEL_UNITS",
    "DYNPICK_SENSITIVITY",
    "DYNPICK_ZERO",
    "DynPickCalibration",
    "DynPickRecording",
    "FrameParser",
    "encode_frames",
    "parse_sensitivity",
    "read_dynpick",
    "read_serial",
    "to_dataset",
    "write_frames",
]

DYNPICK_SENSITIVITY = (32.800, 32.815, 32.835, 1653.801, 1634.816, 1636.136)
DYNPICK_ZERO = (8192.0,) * 6
LSB_MAX = 0x3FFF
FRAME_BYTES = 27
CHANNEL_NAMES = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")
CHANNEL_UNITS = ("N", "N", "N", "N·m", "N·m", "N·m")
_HEX = frozenset(b"0123456789abcdefABCDEF")


@dataclass(frozen=True)
class DynPickCalibration:
    """Zero points and main-axis sensitivities of one sensor (Eq. 1).

    Parameters
    ----------
    sensitivity : tuple of 6 float
        LSB/N for Fx, Fy, Fz and LSB/(N·m) for Mx, My, Mz.
    zero : tuple of 6 float
        Zero-point output value [LSB] per axis (nominal 8192).
    """

    sensitivity: tuple[float, ...] = DYNPICK_SENSITIVITY
    zero: tuple[float, ...] = DYNPICK_ZERO

    def __post_init__(self) -> None:
        for name in ("sensitivity", "zero"):
            v = getattr(self, name)
            if isinstance(v, int | float):
                v = (float(v),) * 6
            v = tuple(float(x) for x in v)
            if len(v) != 6:
                raise ConfigError(f"DynPick {name} needs 6 values (Fx..Mz), got {len(v)}")
            object.__setattr__(self, name, v)
        if any(s == 0 or not np.isfinite(s) for s in self.sensitivity):
            raise ConfigError(
                f"DynPick sensitivities must be finite and non-zero, got {self.sensitivity}"
            )
        if any(not 0 <= z <= LSB_MAX for z in self.zero):
            raise ConfigError(f"DynPick zero points must be in [0, {LSB_MAX}] LSB, got {self.zero}")

    def to_si(self, counts: Any) -> np.ndarray:
        """Detected values [LSB] (T, 6) -> loads [N, N·m] (T, 6) by Eq. 1."""
        c = np.asarray(counts, dtype=float)
        return (c - np.asarray(self.zero)) / np.asarray(self.sensitivity)

    def to_lsb(self, values: Any) -> np.ndarray:
        """Loads [N, N·m] (T, 6) -> detected values [LSB], rounded and clipped to 14 bits."""
        v = np.asarray(values, dtype=float)
        c = np.rint(v * np.asarray(self.sensitivity) + np.asarray(self.zero))
        return np.clip(c, 0, LSB_MAX).astype(np.int64)


def parse_sensitivity(text: str | bytes) -> tuple[float, ...]:
    """Parse the sensor's sensitivity reply ``"32.800,32.815,...,1636.136"`` (6 values)."""
    if isinstance(text, bytes):
        text = text.decode("ascii", errors="replace")
    parts = [p.strip() for p in text.strip().split(",") if p.strip()]
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 6:
        raise FormatError(
            f"DynPick sensitivity reply {text!r}: expected 6 comma-separated decimals (Fx..Mz)"
        )
    return values


@dataclass
class DynPickRecording:
    """What was read from a DynPick log or stream.

    Attributes
    ----------
    counts : ndarray of shape (T, 6) int64
        Detected values [LSB] of the valid frames, in order.
    values : ndarray of shape (T, 6) float64
        The same in N (Fx, Fy, Fz) and N·m (Mx, My, Mz), by Eq. 1.
    record_numbers : ndarray of shape (T,) int64
        The frames' record numbers 0..9.
    sample_index : ndarray of shape (T,) int64
        Position of each valid frame in the sensor's sample sequence (gaps included), so
        ``sample_index / sample_rate`` is its time.
    n_corrupt, n_truncated, n_dropped : int
        Bad frames skipped, incomplete trailing frames, samples missing by record number.
    calibration : DynPickCalibration
    source : str
    """

    counts: np.ndarray
    values: np.ndarray
    record_numbers: np.ndarray
    sample_index: np.ndarray
    n_corrupt: int = 0
    n_truncated: int = 0
    n_dropped: int = 0
    calibration: DynPickCalibration = field(default_factory=DynPickCalibration)
    source: str = ""

    def __len__(self) -> int:
        return len(self.counts)

    def summary(self) -> dict[str, Any]:
        """Counts of good, corrupt, truncated and dropped frames."""
        return {
            "source": self.source,
            "frames": len(self),
            "corrupt": self.n_corrupt,
            "truncated": self.n_truncated,
            "dropped": self.n_dropped,
        }


class FrameParser:
    """Incremental parser: feed bytes as they arrive, collect valid frames.

    Parameters
    ----------
    calibration : DynPickCalibration, optional
    """

    def __init__(self, calibration: DynPickCalibration | None = None):
        self.calibration = calibration or DynPickCalibration()
        self._buf = bytearray()
        self._counts: list[tuple[int, ...]] = []
        self._records: list[int] = []
        self._index: list[int] = []
        self.n_corrupt = 0
        self.n_dropped = 0
        self._last: int | None = None
        self._next_index = 0

    @property
    def n_frames(self) -> int:
        """Valid frames parsed so far."""
        return len(self._counts)

    def feed(self, data: bytes) -> int:
        """Parse the complete lines in ``data`` (plus what was buffered); returns lines seen."""
        self._buf.extend(data)
        lines = 0
        while True:
            end = self._buf.find(b"\r\n")
            if end < 0:
                # A line far longer than a frame without CRLF is garbage: drop it, keep the tail.
                if len(self._buf) > 4 * FRAME_BYTES:
                    self.n_corrupt += 1
                    del self._buf[:-FRAME_BYTES]
                return lines
            line = bytes(self._buf[:end])
            del self._buf[: end + 2]
            lines += 1
            self._line(line)

    def _line(self, line: bytes) -> None:
        if len(line) == 0:
            return  # blank line between frames: not a frame, not corrupt
        if (
            len(line) != FRAME_BYTES - 2
            or not 0x30 <= line[0] <= 0x39
            or not _HEX.issuperset(line[1:])
        ):
            self.n_corrupt += 1
            return
        vals = tuple(int(line[1 + 4 * i : 5 + 4 * i], 16) for i in range(6))
        if max(vals) > LSB_MAX:
            self.n_corrupt += 1
            return
        rec = line[0] - 0x30
        gap = 0 if self._last is None else (rec - self._last - 1) % 10
        self.n_dropped += gap
        self._next_index += gap
        self._last = rec
        self._counts.append(vals)
        self._records.append(rec)
        self._index.append(self._next_index)
        self._next_index += 1

    def finish(self, source: str = "") -> DynPickRecording:
        """The recording so far; bytes after the last CRLF count as one truncated frame."""
        truncated = 1 if self._buf.strip(b"\r\n") else 0
        counts = np.asarray(self._counts, dtype=np.int64).reshape(-1, 6)
        return DynPickRecording(
            counts=counts,
            values=self.calibration.to_si(counts),
            record_numbers=np.asarray(self._records, dtype=np.int64),
            sample_index=np.asarray(self._index, dtype=np.int64),
            n_corrupt=self.n_corrupt,
            n_truncated=truncated,
            n_dropped=self.n_dropped,
            calibration=self.calibration,
            source=source,
        )


def read_dynpick(
    path: str | Path, calibration: DynPickCalibration | None = None
) -> DynPickRecording:
    """Read a DynPick log (raw frames as the sensor sends them) from a file."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise FormatError(f"{path}: cannot read DynPick log ({exc})") from None
    parser = FrameParser(calibration)
    parser.feed(data)
    return parser.finish(source=str(path))


def read_serial(
    port: Any,
    *,
    n_frames: int | None = None,
    duration: float | None = None,
    idle_timeout: float = 1.0,
    baudrate: int = 921600,
    start_command: bytes | None = None,
    stop_command: bytes | None = None,
    calibration: DynPickCalibration | None = None,
) -> DynPickRecording:
    """Read frames from a serial port (pyserial) until enough arrived or the line went quiet.

    Parameters
    ----------
    port : str or serial-like
        A device name (``"/dev/ttyUSB0"``) opened with pyserial, or an open object with
        ``read(n)`` / ``write(b)`` (e.g. ``serial.Serial``).
    n_frames : int, optional
        Stop after this many lines (valid or corrupt).
    duration : float, optional
        Stop after this many seconds.
    idle_timeout : float, default 1.0
        Stop when no byte arrived for this many seconds.
    baudrate : int, default 921600
    start_command, stop_command : bytes, optional
        Sent before and after reading (e.g. ``b"S"`` / ``b"E"`` for continuous output).
    calibration : DynPickCalibration, optional
    """
    if n_frames is None and duration is None and idle_timeout is None:
        raise ConfigError(
            "read_serial needs n_frames, duration or idle_timeout to know when to stop"
        )
    own = isinstance(port, str | Path)
    if own:
        try:
            import serial
        except ImportError:  # pragma: no cover - pyserial is a dependency
            raise ConfigError(
                "reading a serial port needs pyserial: pip install pyserial"
            ) from None
        try:
            dev = serial.Serial(str(port), baudrate=baudrate, timeout=0.05)
        except (serial.SerialException, OSError) as exc:
            raise FormatError(f"{port}: cannot open serial port ({exc})") from None
        name = str(port)
    else:
        dev = port
        name = str(getattr(port, "port", None) or getattr(port, "name", "serial"))
    parser = FrameParser(calibration)
    lines = 0
    try:
        if start_command:
            dev.write(start_command)
        t0 = last = time.monotonic()
        while True:
            chunk = dev.read(max(FRAME_BYTES, getattr(dev, "in_waiting", 0) or 0))
            now = time.monotonic()
            if chunk:
                last = now
                lines += parser.feed(chunk)
            if n_frames is not None and lines >= n_frames:
                break
            if duration is not None and now - t0 >= duration:
                break
            if idle_timeout is not None and now - last >= idle_timeout:
                break
        if stop_command:
            dev.write(stop_command)
    except OSError as exc:
        # A port that disappears mid-read ends the recording; what was read is kept.
        name = f"{name} (closed early: {exc})"
    finally:
        if own:
            dev.close()
    return parser.finish(source=name)


def encode_frames(counts: Any, start_record: int = 0) -> bytes:
    """Detected values (T, 6) in 0..0x3FFF -> the sensor's byte stream (27 bytes a frame)."""
    c = np.asarray(counts)
    if c.ndim != 2 or c.shape[1] != 6:
        raise DataError(f"DynPick frames need counts of shape (T, 6), got {c.shape}")
    if not np.issubdtype(c.dtype, np.integer) or (c < 0).any() or (c > LSB_MAX).any():
        raise DataError(f"DynPick counts must be integers in [0, {LSB_MAX}]")
    out = bytearray()
    for i, row in enumerate(c.tolist()):
        out += b"%d%04X%04X%04X%04X%04X%04X\r\n" % ((start_record + i) % 10, *row)
    return bytes(out)


def write_frames(path: str | Path, counts: Any, start_record: int = 0) -> Path:
    """Write detected values (T, 6) as a raw DynPick log (atomic)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(encode_frames(counts, start_record))
    tmp.replace(path)
    return path


def to_dataset(
    recording: DynPickRecording,
    *,
    sample_rate: float | None = None,
    channels: Sequence[str] = CHANNEL_NAMES,
    window: int | None = None,
    meta: dict[str, Any] | None = None,
):
    """A :class:`~assemblykit.data.Dataset` from a recording.

    Parameters
    ----------
    recording : DynPickRecording
    sample_rate : float, optional
        Sensor output rate [Hz], stored in the dataset.
    channels : sequence of str, default all six
        Which of ``Fx Fy Fz Mx My Mz`` to keep (e.g. ``("Fz",)`` for seed 000).
    window : int, optional
        Cut the recording into consecutive windows of this many samples (the tail that does
        not fill a window is dropped); default one sample holding the whole recording.
    meta : dict, optional
        Added to the dataset's metadata (with the frame counts).
    """
    from assemblykit.data import Dataset

    idx = []
    for ch in channels:
        if ch not in CHANNEL_NAMES:
            raise DataError(f"unknown DynPick channel {ch!r}; expected some of {CHANNEL_NAMES}")
        idx.append(CHANNEL_NAMES.index(ch))
    if len(recording) == 0:
        raise DataError(f"{recording.source or 'recording'}: no valid DynPick frames")
    x = recording.values[:, idx].T.astype(np.float32)  # (c, T)
    if window is None:
        X = x[None]
    else:
        if window < 1:
            raise DataError(f"window must be >= 1 sample, got {window}")
        n = x.shape[1] // window
        if n == 0:
            raise DataError(
                f"recording has {x.shape[1]} samples, fewer than one window of {window}"
            )
        X = x[:, : n * window].reshape(len(idx), n, window).transpose(1, 0, 2)
    m = {"source": "dynpick", **recording.summary(), **(meta or {})}
    m["calibration"] = {
        "sensitivity": list(recording.calibration.sensitivity),
        "zero": list(recording.calibration.zero),
    }
    return Dataset(
        X=X,
        channel_names=tuple(CHANNEL_NAMES[i] for i in idx),
        channel_units=tuple(CHANNEL_UNITS[i] for i in idx),
        sample_rate=sample_rate,
        meta=m,
    )

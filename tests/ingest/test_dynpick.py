import os
import threading

import numpy as np
import pytest

from assemblykit.data import Dataset
from assemblykit.errors import ConfigError, DataError, FormatError
from assemblykit.ingest.dynpick import (
    DYNPICK_SENSITIVITY,
    DynPickCalibration,
    FrameParser,
    encode_frames,
    parse_sensitivity,
    read_dynpick,
    read_serial,
    to_dataset,
    write_frames,
)


def _counts(n=30, seed=0):
    return np.random.default_rng(seed).integers(0, 0x4000, size=(n, 6))


def test_frames_are_27_bytes_and_round_trip_exactly(tmp_path):
    c = _counts()
    raw = encode_frames(c, start_record=7)
    assert len(raw) == 27 * len(c)
    assert raw[:1] == b"7" and raw[27:28] == b"8" and raw[3 * 27 : 3 * 27 + 1] == b"0"
    rec = read_dynpick(write_frames(tmp_path / "log.txt", c, start_record=7))
    np.testing.assert_array_equal(rec.counts, c)
    np.testing.assert_array_equal(rec.record_numbers, (np.arange(30) + 7) % 10)
    assert (rec.n_corrupt, rec.n_truncated, rec.n_dropped) == (0, 0, 0)


def test_equation_1_converts_lsb_to_newton_and_newton_metre():
    # seed 000 Eq. 1: (detected - zero point) / main-axis sensitivity
    raw = b"0%04X%04X%04X%04X%04X%04X\r\n" % (
        8192 + 328,
        8192,
        8192 - 3283,
        8192 + 1654,
        8192,
        0x3FFF,
    )
    p = FrameParser()
    p.feed(raw)
    v = p.finish().values[0]
    np.testing.assert_allclose(v[:4], [328 / 32.800, 0.0, -3283 / 32.835, 1654 / 1653.801])
    assert v[5] == pytest.approx((0x3FFF - 8192) / 1636.136)
    cal = DynPickCalibration(zero=(8000.0,) * 6)
    assert cal.to_si([[8000] * 6])[0] == pytest.approx(np.zeros(6))
    np.testing.assert_array_equal(
        cal.to_lsb(cal.to_si([[8100, 1, 2, 3, 4, 16383]])), [[8100, 1, 2, 3, 4, 16383]]
    )


def test_corrupt_truncated_frames_are_counted_and_skipped_and_gaps_are_dropped_samples():
    good = encode_frames(_counts(10))  # records 0..9
    lines = good.split(b"\r\n")[:-1]
    bad = [
        lines[0],
        b"X" + lines[1][1:],  # record number not a digit
        lines[2][:10] + b"G" + lines[2][11:],  # not hexadecimal
        b"3" + b"4000" + lines[3][5:],  # above 0x3FFF
        lines[4][:-3],  # too short
        lines[5],
        # 6, 7 lost on the line: two dropped samples
        lines[8],
        lines[9],
    ]
    data = b"\r\n".join(bad) + b"\r\n" + lines[0][:12]  # truncated tail
    p = FrameParser()
    p.feed(data)
    rec = p.finish()
    np.testing.assert_array_equal(rec.record_numbers, [0, 5, 8, 9])
    assert rec.n_corrupt == 4
    assert rec.n_truncated == 1
    # records 1-4 (corrupt) and 6-7 (lost) are missing from the sequence
    assert rec.n_dropped == 6
    np.testing.assert_array_equal(rec.sample_index, [0, 5, 8, 9])


def test_garbage_never_crashes_the_parser():
    rng = np.random.default_rng(3)
    p = FrameParser()
    for _ in range(50):
        p.feed(rng.integers(0, 256, size=rng.integers(1, 200), dtype=np.uint8).tobytes())
    p.feed(encode_frames(_counts(3)))
    rec = p.finish()
    assert len(rec) >= 2  # the first good frame may share a line with garbage
    assert rec.n_corrupt > 0


def test_feeding_byte_by_byte_equals_feeding_at_once():
    raw = encode_frames(_counts(12))
    p = FrameParser()
    for i in range(len(raw)):
        p.feed(raw[i : i + 1])
    np.testing.assert_array_equal(p.finish().counts, _counts(12))


def test_serial_stream_through_a_pseudo_terminal():
    serial = pytest.importorskip("serial")
    master, slave = os.openpty()
    c = _counts(40, seed=1)
    raw = encode_frames(c)
    corrupt = b"1ZZZZ000000000000000000000\r\n"
    port = serial.Serial(os.ttyname(slave), timeout=0.05)
    try:
        writer = threading.Thread(
            target=lambda: (
                os.write(master, raw[: 20 * 27] + corrupt),
                os.write(master, raw[20 * 27 :]),
            )
        )
        writer.start()
        rec = read_serial(port, n_frames=41, idle_timeout=2.0)
        writer.join()
    finally:
        port.close()
        os.close(master)
        os.close(slave)
    np.testing.assert_array_equal(rec.counts, c)
    assert rec.n_corrupt == 1 and rec.n_dropped == 0


def test_to_dataset_names_channels_units_and_windows():
    rec = FrameParser()
    rec.feed(encode_frames(_counts(25)))
    r = rec.finish(source="x")
    ds = to_dataset(r, sample_rate=1000.0)
    assert ds.X.shape == (1, 6, 25)
    assert ds.channel_units == ("N", "N", "N", "N·m", "N·m", "N·m")
    w = to_dataset(r, channels=("Fz",), window=10)
    assert w.X.shape == (2, 1, 10)
    np.testing.assert_allclose(w.X[1, 0], r.values[10:20, 2].astype(np.float32))
    with pytest.raises(DataError, match="unknown DynPick channel"):
        to_dataset(r, channels=("Fw",))


def test_bad_calibration_and_files_raise_clear_errors(tmp_path):
    with pytest.raises(ConfigError, match="6 values"):
        DynPickCalibration(sensitivity=(1.0, 2.0))
    with pytest.raises(FormatError, match="cannot read"):
        read_dynpick(tmp_path / "missing.log")
    with pytest.raises(FormatError, match="6 comma-separated"):
        parse_sensitivity("32.8,32.8")
    assert (
        parse_sensitivity(b"32.800,32.815,32.835,1653.801,1634.816,1636.136\r\n")
        == DYNPICK_SENSITIVITY
    )


def test_cli_ingests_a_log(tmp_path):
    from typer.testing import CliRunner

    from assemblykit.cli import app

    log = write_frames(tmp_path / "log.txt", _counts(20))
    out = tmp_path / "d.h5"
    res = CliRunner().invoke(
        app, ["ingest", "dynpick", str(log), "--out", str(out), "--sample-rate", "1000"]
    )
    assert res.exit_code == 0, res.output
    assert "20 frames" in res.output
    ds = Dataset.load(out)
    assert ds.X.shape == (1, 6, 20) and ds.sample_rate == 1000.0

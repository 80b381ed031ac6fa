"""CSV layouts (long, wide, files): round trips, the load() door, and one clear error each."""

from __future__ import annotations

import numpy as np
import pytest

from assemblykit.data import Dataset, load, read_series_csv, write_series_csv
from assemblykit.errors import ConfigError, FormatError


@pytest.fixture
def ragged():
    rng = np.random.default_rng(0)
    lengths = np.array([6, 6, 4, 3, 6, 5])
    X = rng.normal(size=(6, 2, 6)).astype(np.float32)
    for i, L in enumerate(lengths):
        X[i, :, L:] = X[i, :, L - 1 : L]  # padded with the last value, as the reader pads
    return Dataset(
        X=X,
        y=np.array([0, 1, 2, 0, 1, 2]),
        class_names=["RP", "GASF", "MTF"],
        groups=np.array([3, 3, 1, 1, 2, 2]),
        targets=rng.normal(size=(6, 2)),
        target_names=["dx", "dy"],
        target_units=["mm", "mm"],
        channel_names=["fx", "fz"],
        lengths=lengths,
    )


def _assert_same(a: Dataset, b: Dataset) -> None:
    np.testing.assert_array_equal(a.X, b.X)
    np.testing.assert_array_equal(a.lengths, b.lengths)
    np.testing.assert_array_equal(a.y, b.y)
    np.testing.assert_array_equal(a.groups, b.groups)
    np.testing.assert_array_equal(a.targets, b.targets)
    assert a.channel_names == b.channel_names and a.target_names == b.target_names


def test_long_csv_round_trip_is_exact(tmp_path, ragged):
    path = write_series_csv(ragged, tmp_path / "log.csv")
    back = read_series_csv(
        path, time_col="step", group_col="group", target_cols=["dx", "dy"],
        class_names=ragged.class_names, length_policy="pad", target_units=["mm", "mm"],
    )  # fmt: skip
    _assert_same(back, ragged)
    assert back.class_names == ragged.class_names and back.groups.dtype == np.int64
    assert back.meta["sample_ids"] == [str(i) for i in range(6)]


def test_long_csv_orders_rows_by_time_and_keeps_sample_order(tmp_path):
    (tmp_path / "a.csv").write_text("sample,t,label,fz\nb,1,x,11\na,0,y,1\nb,0,x,10\na,1,y,2\n")
    ds = read_series_csv(tmp_path / "a.csv", time_col="t")
    np.testing.assert_array_equal(ds.X[:, 0], [[10, 11], [1, 2]])
    assert ds.meta["sample_ids"] == ["b", "a"] and ds.class_names == ("x", "y")
    np.testing.assert_array_equal(ds.y, [0, 1])


def test_wide_csv_round_trip(tmp_path, ragged):
    path = write_series_csv(ragged, tmp_path / "wide.csv", layout="wide")
    back = read_series_csv(
        path, layout="wide", channels=["fx", "fz"], group_col="group",
        target_cols=["dx", "dy"], class_names=ragged.class_names, length_policy="pad",
    )  # fmt: skip
    _assert_same(back, ragged)


def test_wide_univariate_reads_every_other_column_as_a_step(tmp_path):
    (tmp_path / "ucr.csv").write_text("label,v0,v1,v2\n1,0.5,0.25,0\n2,1,2,3\n")
    ds = read_series_csv(tmp_path / "ucr.csv", layout="wide", sample_col=None)
    assert ds.X.shape == (2, 1, 3) and ds.class_names == ("1", "2")
    np.testing.assert_array_equal(ds.X[1, 0], [1, 2, 3])


def test_files_layout_labels_from_subfolders_and_groups_from_names(tmp_path):
    for label, group, k in [("ok", "p1", 0), ("ok", "p2", 1), ("jam", "p1", 2)]:
        (tmp_path / label).mkdir(exist_ok=True)
        (tmp_path / label / f"{group}_{k}.csv").write_text(f"t,fz,mz\n0,{k},1\n1,{k + 1},2\n")
    ds = read_series_csv(
        tmp_path, layout="files", time_col="t",
        name_pattern=r"(?P<label>[^/]+)/(?P<group>p\d)_\d+\.csv",
    )  # fmt: skip
    assert ds.meta["sample_ids"] == ["jam/p1_2", "ok/p1_0", "ok/p2_1"]
    assert ds.class_names == ("jam", "ok") and list(ds.y) == [0, 1, 1]
    assert list(ds.groups) == ["p1", "p1", "p2"] and ds.channel_names == ("fz", "mz")
    np.testing.assert_array_equal(ds.X[0], [[2, 3], [1, 2]])


def test_files_layout_label_from_column_and_load_of_directory(tmp_path):
    for k, label in enumerate(["a", "b"]):
        (tmp_path / f"s{k}.csv").write_text(f"label,fz\n{label},{k}\n{label},{k}\n")
    ds = load(tmp_path)
    assert ds.class_names == ("a", "b") and ds.X.shape == (2, 1, 2)


def test_load_dispatches_on_path_kind(tmp_path, ragged):
    h5 = ragged.save(tmp_path / "d.h5")
    _assert_same(load(h5), ragged)
    with pytest.raises(ConfigError, match="do not apply"):
        load(h5, length_policy="pad")
    csv = write_series_csv(ragged, tmp_path / "d.csv")
    assert len(load(str(csv), time_col="step", length_policy="pad")) == 6
    with pytest.raises(FormatError, match="no such file"):
        load(tmp_path / "missing.h5")
    with pytest.raises(FormatError, match="no such file"):
        load("runs/none.csv")


# ---- malformed inputs: one FormatError naming the file, the column and the expected form --
GOOD = "sample,label,fz\ns0,a,1\ns0,a,2\ns1,b,3\ns1,b,4\n"
MALFORMED = {
    "empty file": ("", {}, ["empty"]),
    "header only": ("sample,label,fz\n", {}, ["no data rows"]),
    "missing label column": ("sample,fz\ns0,1\n", {}, ["'label'", "missing"]),
    "missing time column": (GOOD, {"time_col": "t"}, ["'t'", "missing"]),
    "non-numeric value": (
        "sample,label,fz\ns0,a,1\ns0,a,x1\n", {}, ["'fz'", "data row 2", "'x1'", "number"]
    ),
    "NaN value": ("sample,label,fz\ns0,a,1\ns0,a,nan\n", {}, ["'fz'", "data row 2", "NaN"]),
    "empty cell": ("sample,label,fz\ns0,a,1\ns0,a,\n", {}, ["'fz'", "data row 2"]),
    "label changes within a sample": (
        "sample,label,fz\ns0,a,1\ns0,b,2\n", {}, ["'label'", "'s0'", "constant", "data row 2"]
    ),
    "unequal lengths": (
        "sample,label,fz\ns0,a,1\ns0,a,2\ns1,b,3\n", {}, ["'s1'", "length_policy", "equal"]
    ),
    "repeated time": (
        "sample,t,label,fz\ns0,0,a,1\ns0,0,a,2\n", {"time_col": "t"}, ["'t'", "repeats"]
    ),
    "missing channel column": (GOOD, {"channels": ["fx"]}, ["'fx'", "missing"]),
    "label not in class_names": (GOOD, {"class_names": ["a"]}, ["'b'", "class_names"]),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_long_csv_raises_one_clear_error(tmp_path, case):
    text, options, words = MALFORMED[case]
    path = tmp_path / "bad_input.csv"
    path.write_text(text)
    with pytest.raises(FormatError) as info:
        read_series_csv(path, **options)
    message = str(info.value)
    assert "bad_input.csv" in message
    for word in words:
        assert word in message, (word, message)


def test_missing_file_names_the_path(tmp_path):
    with pytest.raises(FormatError, match="nothere.csv.*no such"):
        read_series_csv(tmp_path / "nothere.csv")


def test_wide_nan_inside_a_series_is_an_error(tmp_path):
    (tmp_path / "w.csv").write_text("label,v0,v1,v2\n1,0.5,,0\n")
    with pytest.raises(FormatError, match=r"w\.csv.*'v1'.*data row 1.*inside"):
        read_series_csv(tmp_path / "w.csv", layout="wide", sample_col=None)


def test_files_layout_errors_name_the_file(tmp_path):
    (tmp_path / "ok_1.csv").write_text("fz\n1\n2\n")
    (tmp_path / "odd.csv").write_text("fz\n1\n2\n")
    with pytest.raises(FormatError, match="odd.csv.*name_pattern"):
        read_series_csv(tmp_path, layout="files", name_pattern=r"(?P<label>[a-z]+)_\d+\.csv")
    with pytest.raises(FormatError, match=r"odd.csv: missing required column.*'label'"):
        read_series_csv(tmp_path, layout="files")
    (tmp_path / "odd.csv").write_text("fx\n1\n2\n")
    with pytest.raises(FormatError, match=r"ok_1.csv: channel columns \['fz'\] differ"):
        read_series_csv(tmp_path, layout="files", label_col=None)
    with pytest.raises(FormatError, match=r"ok_1.csv: missing channel column.*'fx'"):
        read_series_csv(tmp_path, layout="files", label_col=None, channels=["fx"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(FormatError, match="no .csv files"):
        read_series_csv(tmp_path / "empty", layout="files")

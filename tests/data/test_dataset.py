import h5py
import numpy as np
import pytest

from assemblykit.data import Dataset, DatasetWriter, load_dataset
from assemblykit.errors import DataError, FormatError


def _ds(n=12, c=2, length=20, seed=0, **kw):
    rng = np.random.default_rng(seed)
    base = dict(
        X=rng.normal(size=(n, c, length)),
        y=np.arange(n) % 3,
        class_names=["a", "b", "c"],
        targets=rng.normal(size=(n, 2)),
        target_names=["dx", "dy"],
        target_units=["mm", "mm"],
        groups=np.arange(n) // 2,
        split=np.where(np.arange(n) < n // 2, "train", "test"),
        channel_names=[f"f{i}" for i in range(c)],
        channel_units=["N"] * c,
        sample_rate=500.0,
        meta={"task": "unit", "nested": {"k": [1, 2]}},
    )
    base.update(kw)
    return Dataset(**base)


def test_construction_casts_and_keeps_names():
    ds = _ds()
    assert ds.X.dtype == np.float32 and ds.X.shape == (12, 2, 20)
    assert ds.y.dtype == np.int64 and ds.n_classes == 3
    assert ds.targets.dtype == np.float32 and ds.target_units == ("mm", "mm")
    assert Dataset(X=np.zeros((3, 7))).X.shape == (3, 1, 7)  # univariate (n, L)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(X=np.zeros((2, 3, 4, 5))), "shape"),
        (dict(X=np.array([[[np.nan, 1.0]]]), y=None, targets=None, groups=None, split=None), "NaN"),
        (dict(y=np.arange(12) % 5), r"class ids in \[0, 3\)"),
        (dict(y=np.full(12, 0.5)), "integer"),
        (dict(y=np.zeros(11, dtype=int)), r"y must have shape \(12,\)"),
        (dict(targets=np.zeros((12, 3))), "3 columns"),
        (dict(split=np.full(12, "val")), "train"),
        (dict(channel_names=["only-one"]), "2 channels"),
        (dict(sample_rate=-1.0), "positive"),
        (dict(groups=np.zeros(3)), "groups"),
        (dict(nan_policy="ignore"), "nan_policy"),
    ],
)
def test_bad_input_is_one_clear_error(kwargs, match):
    with pytest.raises(DataError, match=match):
        if "X" in kwargs and kwargs["X"].ndim == 3 and kwargs["X"].shape[0] == 1:
            Dataset(**kwargs)
        else:
            _ds(**kwargs)


def test_nan_allowed_when_asked():
    X = np.ones((2, 1, 3))
    X[0, 0, 1] = np.nan
    ds = Dataset(X=X, nan_policy="allow")
    assert np.isnan(ds.X[0, 0, 1])


def test_subset_concat_and_official_split():
    ds = _ds()
    part = ds.subset(np.array([1, 3, 5]))
    assert len(part) == 3 and np.array_equal(part.groups, ds.groups[[1, 3, 5]])
    tr, te = ds.train_test()
    assert len(tr) == 6 and set(tr.split) == {"train"} and set(te.split) == {"test"}
    both = Dataset.concat([tr, te])
    assert np.array_equal(both.X, ds.X) and both.meta == ds.meta


def test_hdf5_round_trip_is_bit_identical(tmp_path):
    ds = _ds(images=np.random.default_rng(1).integers(0, 255, (12, 3, 8, 8), dtype=np.uint8))
    path = ds.save(tmp_path / "d.h5")
    back = load_dataset(path)
    for name in ("X", "y", "targets", "images", "groups", "split"):
        a, b = getattr(ds, name), getattr(back, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name
    assert back.meta == ds.meta and back.class_names == ds.class_names
    assert back.sample_rate == 500.0 and back.channel_units == ("N", "N")
    with h5py.File(path) as f:  # chunked and compressed
        assert f["X"].compression == "gzip" and f["X"].chunks is not None
    assert not list(tmp_path.glob(".*tmp*"))  # no temp file left behind


def test_loading_bad_files_names_the_file(tmp_path):
    with pytest.raises(FormatError, match="no such dataset file"):
        load_dataset(tmp_path / "missing.h5")
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not hdf5 at all")
    with pytest.raises(FormatError, match="junk.h5"):
        load_dataset(junk)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["X"] = np.zeros((2, 1, 3))
    with pytest.raises(FormatError, match="not an assemblykit dataset"):
        load_dataset(other)
    good = _ds().save(tmp_path / "good.h5")
    data = good.read_bytes()
    trunc = tmp_path / "trunc.h5"
    trunc.write_bytes(data[: len(data) // 2])
    with pytest.raises(FormatError, match="trunc.h5"):
        load_dataset(trunc)


def test_writer_appends_and_resumes(tmp_path):
    ds = _ds()
    out = tmp_path / "rec.h5"
    w = DatasetWriter(out, ds.subset([0]))
    w.append(ds.subset([0, 1]), key="ep0")
    w.append(ds.subset([2, 3]), key="ep1")
    w.close(finalize=False)  # interrupted: partial kept, no final file
    assert not out.exists() and out.with_name("rec.h5.partial").exists()
    w = DatasetWriter(out, ds.subset([0]))
    assert w.done_keys == {"ep0", "ep1"}
    w.append(ds.subset([0, 1]), key="ep0")  # already there: skipped
    w.append(ds.subset(range(4, 12)), key="ep2")
    w.close()
    back = load_dataset(out)
    assert np.array_equal(back.X, ds.X) and np.array_equal(back.split, ds.split)


def test_writer_resumes_only_under_the_same_resume_key(tmp_path):
    # a recording begun under one simulator version is not continued under another (its
    # episodes would not match); the same version resumes; the final file holds no key
    ds = _ds()
    out = tmp_path / "rec.h5"
    w = DatasetWriter(out, ds.subset([0]), resume_key={"mujoco": "4.1.0"})
    w.append(ds.subset([0, 1]), key="ep0")
    w.close(finalize=False)
    with pytest.raises(FormatError, match="4.1.0"):
        DatasetWriter(out, ds.subset([0]), resume_key={"mujoco": "4.2.0"})
    w = DatasetWriter(out, ds.subset([0]), resume_key={"mujoco": "4.1.0"})
    assert w.done_keys == {"ep0"}
    w.append(ds.subset(range(2, 12)), key="ep1")
    w.close()
    plain = tmp_path / "plain.h5"
    with DatasetWriter(plain, ds.subset([0])) as w:
        w.append(ds.subset([0, 1]), key="ep0")
        w.append(ds.subset(range(2, 12)), key="ep1")
    assert out.read_bytes() == plain.read_bytes()


def test_writer_refuses_mismatched_batches_and_resume(tmp_path):
    ds = _ds()
    with pytest.raises(DataError, match="per-sample shape"):
        with DatasetWriter(tmp_path / "a.h5", ds) as w:
            w.append(_ds(length=21))
    other = _ds(c=3)
    with pytest.raises(FormatError, match="cannot resume"):
        DatasetWriter(tmp_path / "a.h5", other)



def test_dataset_digest_follows_the_samples_not_the_hdf5_encoding(tmp_path, reencode_h5):
    import hashlib

    from assemblykit.data import dataset_digest, save_dataset

    ds = _ds(n=40, length=30)
    p = save_dataset(ds, tmp_path / "a.h5")
    plain = reencode_h5(p, tmp_path / "b.h5")  # contiguous, uncompressed
    packed = reencode_h5(p, tmp_path / "c.h5", chunks=True, compression="gzip", compression_opts=9)
    assert len({hashlib.sha256(q.read_bytes()).hexdigest() for q in (p, plain, packed)}) == 3
    digest = dataset_digest(p)
    assert len(digest) == 64
    assert dataset_digest(plain) == digest == dataset_digest(packed)

    X = ds.X.copy()
    X[17, 1, 5] = np.nextafter(X[17, 1, 5], np.float32(np.inf))  # one value, one ulp
    assert dataset_digest(save_dataset(_ds(n=40, length=30, X=X), tmp_path / "d.h5")) != digest
    meta = _ds(n=40, length=30, meta={"task": "unit", "nested": {"k": [1, 3]}})
    assert dataset_digest(save_dataset(meta, tmp_path / "e.h5")) != digest
    names = _ds(n=40, length=30, channel_names=["g0", "g1"])
    assert dataset_digest(save_dataset(names, tmp_path / "f.h5")) != digest
    split = ds.split.copy()
    split[0] = "test"  # one text value
    assert dataset_digest(save_dataset(_ds(n=40, length=30, split=split), tmp_path / "g.h5")) != digest  # noqa: E501


def test_dataset_digest_ignores_recorder_keys_and_refuses_non_datasets(tmp_path):
    from assemblykit.data import dataset_digest, save_dataset

    ds = _ds()
    w = DatasetWriter(tmp_path / "w.h5", ds.subset([0]))
    w.append(ds.subset(range(6)), key="ep0")
    w.append(ds.subset(range(6, 12)), key="ep1")
    w.close()
    with h5py.File(tmp_path / "w.h5", "r") as f:
        assert "_keys" in f
    assert dataset_digest(tmp_path / "w.h5") == dataset_digest(save_dataset(ds, tmp_path / "s.h5"))

    (tmp_path / "x.csv").write_text("t,x\n0,1\n")
    with pytest.raises(FormatError, match="x.csv"):
        dataset_digest(tmp_path / "x.csv")
    raw = tmp_path / "plain.h5"
    with h5py.File(raw, "w") as f:
        f["X"] = np.zeros((2, 3))
    with pytest.raises(FormatError, match="not an assemblykit dataset"):
        dataset_digest(raw)

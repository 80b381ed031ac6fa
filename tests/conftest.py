"""Fixtures shared by every test folder."""

import pytest


def _reencode_h5(src, dst, **create):
    """``src``'s root attributes and fields written again by h5py with other storage
    settings (default: contiguous, uncompressed). This is what another h5py / HDF5 build
    does to a dataset file: other bytes, the same samples. Returns ``dst``."""
    import h5py

    with h5py.File(src, "r") as a, h5py.File(dst, "w") as b:
        for k, v in a.attrs.items():
            b.attrs[k] = v
        for name in a:
            b.create_dataset(name, data=a[name][()], dtype=a[name].dtype, **create)
    return dst


@pytest.fixture
def reencode_h5():
    """:func:`_reencode_h5`: a dataset file rewritten to other bytes, the same samples."""
    return _reencode_h5

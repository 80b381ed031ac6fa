"""Write the ``images_*.h5`` seed files of the fuzz corpus (run once; the files are kept).

``python tests/safety/make_image_corpus.py`` rewrites them. Each is a tiny assemblykit
dataset (3 samples, ``images`` (3, 6, 4, 4) uint8 named by ``meta["image_layout"]``, as the
mpcc/caec recorders write them, X (3, 1, 1) and targets (3, 2)) with one thing wrong in its
images; ``images_valid.h5`` has nothing wrong. They are written with h5py directly
(``libver="latest"``: small files) in the layout :func:`assemblykit.data._store.save_dataset`
uses, so that a malformed field reaches the reader as it would from a foreign or damaged
file. :data:`EXPECTED` is what the reader must say about each (checked by
``test_fuzz_readers.py``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

CORPUS = Path(__file__).parent / "corpus"
N, C, H, W = 3, 6, 4, 4
LAYOUT = [f"{pose}_cam_x_{c}" for pose in ("ref", "dev") for c in "RGB"]

#: stem -> a fragment of the FormatError message (None: the file loads).
EXPECTED = {
    "images_valid": None,
    "images_float_nan": "images have NaN or inf",
    "images_float64_huge": "beyond float32's range",
    "images_bool": "got dtype bool",
    "images_complex": "unsupported dtype complex64",
    "images_text": "images must have shape (3, C, H, W)",
    "images_rank3": "images must have shape (3, C, H, W)",
    "images_zero_width": "C, H, W >= 1",
    "images_n_mismatch": "images must have shape (3, C, H, W), got (2, 6, 4, 4)",
    "images_layout_mismatch": "meta['image_layout'] names 5 channels but images have 6",
    "images_header_shape": "the header says [6, 4, 4]",
    "images_group": "is a Group, not an array",
    "images_forged_shape": "data chunks; truncated or damaged",
    "images_missing_chunks": "has 1 of its 3 data chunks",
    "images_truncated": "not a readable HDF5 file",
}


def _header(images_shape, meta_layout=LAYOUT, shapes=True) -> str:
    h = {
        "class_names": [], "target_names": ["dx", "dy"], "target_units": ["", ""],
        "channel_names": ["none"], "channel_units": [""], "sample_rate": None,
        "meta": {"image_layout": meta_layout}, "nan_policy": "raise",
        "fields": ["X", "targets", "images"],
    }  # fmt: skip
    if shapes:
        h["shapes"] = {"X": [1, 1], "targets": [2], "images": list(images_shape[1:])}
    return json.dumps(h)


def _write(path: Path, images=None, *, layout=LAYOUT, shapes=True, make=None) -> None:
    import h5py

    images = np.arange(N * C * H * W, dtype=np.uint8).reshape(N, C, H, W) if images is None else images  # fmt: skip
    with h5py.File(path, "w", libver="latest") as f:
        f.attrs["format"] = "assemblykit.dataset"
        f.attrs["version"] = 1
        f.attrs["header"] = _header(np.shape(images), layout, shapes)
        f["X"] = np.zeros((N, 1, 1), np.float32)
        f["targets"] = np.full((N, 2), 0.5, np.float32)
        if make is None:
            f["images"] = images
        else:
            make(f)


def main() -> None:
    import h5py

    CORPUS.mkdir(exist_ok=True)
    good = np.arange(N * C * H * W, dtype=np.uint8).reshape(N, C, H, W)
    nan = good.astype(np.float32) / 255
    nan[1, 2, 0, 3] = np.nan
    w = lambda stem, *a, **k: _write(CORPUS / f"{stem}.h5", *a, **k)  # noqa: E731
    w("images_valid")
    w("images_float_nan", nan)
    w("images_float64_huge", np.full((N, C, H, W), 1e300))
    w("images_bool", good > 100)
    w("images_complex", good.astype(np.complex64))
    w("images_text", np.array([b"ref_cam_x.png"] * N, dtype=h5py.string_dtype()), shapes=False)
    w("images_rank3", good[:, 0], shapes=False)
    w("images_zero_width", good[..., :0], shapes=False)
    w("images_n_mismatch", good[:2])
    w("images_layout_mismatch", layout=LAYOUT[:5])
    w("images_header_shape", make=lambda f: f.create_dataset("images", data=good[:, :5]))  # fmt: skip
    w("images_group", make=lambda f: f.create_group("images"))
    # a header and a field that declare 3 x 6 x 40000 x 40000 (28.8 GB) with no data stored
    hdr = json.loads(_header((N, C, 40000, 40000)))

    def forged(f):
        f.attrs["header"] = json.dumps(hdr)
        f.create_dataset("images", shape=(N, C, 40000, 40000), dtype=np.uint8, chunks=(1, 1, 64, 64))  # fmt: skip

    w("images_forged_shape", make=forged)

    def cut(f):  # the images field lost two of its three chunks (a write cut short)
        d = f.create_dataset("images", shape=(N, C, H, W), dtype=np.uint8, chunks=(1, C, H, W))
        d[0] = good[0]

    w("images_missing_chunks", make=cut)
    raw = (CORPUS / "images_valid.h5").read_bytes()
    (CORPUS / "images_truncated.h5").write_bytes(raw[: int(len(raw) * 0.7)])


if __name__ == "__main__":
    main()

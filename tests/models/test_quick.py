"""``quick=True``: a CPU-demo configuration that shrinks work but keeps the model's structure."""

import torch

from assemblykit.models._image_cnn import QUICK_MAX_LENGTH
from assemblykit.registry import MODELS


def test_quick_image_cnn_encodes_long_series_after_paa():
    paper = MODELS.create("rp-cnn").build_graph(1, 150, 2)
    quick = MODELS.create("rp-cnn", quick=True).build_graph(1, 150, 2)
    x = torch.randn(3, 1, 150)
    assert paper.encoder(x).shape[-1] == 150
    assert quick.encoder(x).shape[-1] == QUICK_MAX_LENGTH
    n = lambda m: sum(p.numel() for p in m.parameters())  # noqa: E731
    assert n(quick) < n(paper) / 4


def test_quick_leaves_short_series_as_given():
    quick = MODELS.create("gadf-cnn", quick=True).build_graph(1, 50, 4)
    assert quick.encoder(torch.randn(2, 1, 50)).shape[-1] == 25  # PAA to half, as the paper

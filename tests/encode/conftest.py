"""Fixtures for the encoding tests: pyts as the oracle, imported once per session (~30 s)."""

from __future__ import annotations

import types

import pytest


@pytest.fixture(scope="session")
def pyts_oracle() -> types.SimpleNamespace:
    """pyts's four transformers, imported once (numba compiles them at import)."""
    pytest.importorskip("pyts")
    from pyts.approximation import PiecewiseAggregateApproximation
    from pyts.image import GramianAngularField, MarkovTransitionField, RecurrencePlot

    return types.SimpleNamespace(
        paa=PiecewiseAggregateApproximation,
        rp=RecurrencePlot,
        gaf=GramianAngularField,
        mtf=MarkovTransitionField,
    )

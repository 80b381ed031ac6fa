"""Series -> image encodings (seed 000, section 3.7): PAA, RP, GASF, GADF, MTF.

Each encoding is a batched ``torch.nn.Module`` (``(n, c, L)`` -> ``(n, c, S, S)``, any device)
with a scikit-learn transformer beside it; importing this package registers them in
:data:`assemblykit.registry.ENCODINGS` as "paa", "rp", "gasf", "gadf" and "mtf".
"""

from assemblykit.encode._gramian import GramianAngularField, GramianAngularFieldModule
from assemblykit.encode._markov import MarkovTransitionField, MarkovTransitionFieldModule
from assemblykit.encode._paa import PAAModule, PiecewiseAggregateApproximation
from assemblykit.encode._recurrence import RecurrencePlot, RecurrencePlotModule

__all__ = [
    "GramianAngularField",
    "GramianAngularFieldModule",
    "MarkovTransitionField",
    "MarkovTransitionFieldModule",
    "PAAModule",
    "PiecewiseAggregateApproximation",
    "RecurrencePlot",
    "RecurrencePlotModule",
]

"""Evaluation: metrics, statistics over seeds, plots, run directories and reports."""

from assemblykit.evaluate._metrics import (
    classification_metrics,
    confusion_matrix,
    regression_metrics,
)
from assemblykit.evaluate._report import Report, make_run_dir, markdown_table
from assemblykit.evaluate._stats import mean_ci, paired_test, wilson_interval

__all__ = [
    "Report",
    "classification_metrics",
    "confusion_matrix",
    "make_run_dir",
    "markdown_table",
    "mean_ci",
    "paired_test",
    "regression_metrics",
    "wilson_interval",
]

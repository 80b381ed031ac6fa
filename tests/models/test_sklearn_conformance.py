"""scikit-learn's estimator checks on every classifier of the zoo (tiny, quick configs)."""

from __future__ import annotations

import torch
from sklearn.utils.estimator_checks import parametrize_with_checks

from assemblykit.registry import MODELS

torch.set_num_threads(1)

_NET = dict(max_epochs=2, quick=True, random_state=0, device="cpu")
_IMAGE = dict(conv_channels=(2, 2), dense_units=(4, 4), **_NET)

# Registry name -> tiny parameters that keep each check to a fraction of a second.
TINY: dict[str, dict] = {
    "rp-cnn": _IMAGE,
    "gasf-cnn": _IMAGE,
    "gadf-cnn": _IMAGE,
    "mtf-cnn": dict(_IMAGE, conv_channels=(2, 2, 2)),
    "lstm": dict(hidden_size=4, dense_units=(4, 4), **_NET),
    "bilstm-attention": dict(hidden_size=4, attention_units=4, dense_units=(4, 4), **_NET),
    "gru": dict(hidden_size=4, dense_units=(4,), **_NET),
    "cnn1d": dict(filters=(4, 4, 4), dense_units=4, **_NET),
    "tcn": dict(channels=(4, 4), **_NET),
    "inceptiontime": dict(n_ensemble=1, depth=3, filters=2, bottleneck=2, kernel_sizes=(5, 3, 2), **_NET),
    "lstm-fcn": dict(lstm_units=2, filters=(4, 4, 4), **_NET),
    "minirocket": dict(n_kernels=84, random_state=0),
    "random-forest": dict(n_estimators=5, random_state=0),
}

ESTIMATORS = [MODELS.create(name, **params) for name, params in TINY.items()]

_NETWORKS = [name for name, params in TINY.items() if "max_epochs" in params]
_UNDERTRAINED = (
    "trained for 2 epochs to keep the checks fast, so the net does not reach the check's 0.83 "
    "training accuracy; learning itself is pinned in test_networks.py"
)
_BATCH_ROUNDING = (
    "float32 batched matrix products may round differently (seen: 6e-8 in a probability) when "
    "the rows of a batch change, and the check allows only 1e-9, so it fails now and then; "
    "the difference is rounding, not a dependence between samples"
)
# The only expected failures, each with its reason.
EXPECTED_FAILED_CHECKS: dict[str, dict[str, str]] = {
    name: {
        "check_classifiers_train": _UNDERTRAINED,
        "check_methods_sample_order_invariance": _BATCH_ROUNDING,
        "check_methods_subset_invariance": _BATCH_ROUNDING,
    }
    for name in _NETWORKS
}


def _expected_failed_checks(estimator):
    return EXPECTED_FAILED_CHECKS.get(estimator.registry_name(), {})


def test_the_zoo_is_registered():
    assert set(TINY) <= set(MODELS.list(kind="classifier"))
    assert [est.registry_name() for est in ESTIMATORS] == list(TINY)


@parametrize_with_checks(ESTIMATORS, expected_failed_checks=_expected_failed_checks)
def test_sklearn_compatible(estimator, check):
    check(estimator)

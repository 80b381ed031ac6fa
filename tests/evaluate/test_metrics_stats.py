import numpy as np
import pytest
from scipy import stats

from assemblykit.evaluate import classification_metrics, mean_ci, paired_test, regression_metrics


def _labels_with_recalls(recalls, n=100):
    """y_true/y_pred where class c is right for recalls[c]*n of its n samples."""
    yt, yp = [], []
    k = len(recalls)
    for c, r in enumerate(recalls):
        right = round(r * n)
        yt += [c] * n
        yp += [c] * right + [(c + 1) % k] * (n - right)
    return np.array(yt), np.array(yp)


def test_class_accuracy_mean_and_std_reproduce_seed000_table14():
    # Table 8 per-class accuracies -> Table 14 "Average Class Acc." and "Std." columns.
    for recalls, mean, std in (
        ((0.91, 0.70, 0.56, 0.80), 74.25, 14.88),  # RP (SoftMax)
        ((0.83, 0.75, 0.74, 0.71), 75.75, 5.12),  # RP (L2-SVM Adam); table prints 76
    ):
        m = classification_metrics(*_labels_with_recalls(recalls), n_classes=4)
        assert m["mean_class_accuracy"] * 100 == pytest.approx(mean, abs=0.005)
        assert m["class_accuracy_std"] * 100 == pytest.approx(std, abs=0.01)  # table truncates


def test_precision_recall_f1_and_confusion():
    yt = np.array([0, 0, 0, 1, 1, 2])
    yp = np.array([0, 0, 1, 1, 2, 2])
    m = classification_metrics(yt, yp, 3)
    assert m["confusion_matrix"] == [[2, 1, 0], [0, 1, 1], [0, 0, 1]]
    assert m["accuracy"] == pytest.approx(4 / 6)
    assert m["precision"] == pytest.approx([1.0, 0.5, 0.5])
    assert m["recall"] == pytest.approx([2 / 3, 0.5, 1.0])
    assert m["f1"][0] == pytest.approx(0.8)


def test_regression_metrics():
    m = regression_metrics(np.array([[0.0, 0.0], [1.0, 1.0]]), np.array([[0.5, 0.0], [1.0, 3.0]]))
    assert m["mae"] == [0.25, 1.0] and m["max_abs_error"] == [0.5, 2.0]


def test_mean_ci_is_student_t():
    v = [0.8, 0.82, 0.85, 0.79]
    m, (lo, hi) = mean_ci(v)
    half = stats.t.ppf(0.975, 3) * np.std(v, ddof=1) / 2
    assert m == pytest.approx(np.mean(v)) and hi - m == pytest.approx(half)
    assert mean_ci([0.5]) == (0.5, None)
    assert mean_ci([1.0, 1.0, 0.7], bounds=(0.0, 1.0))[1][1] == 1.0
    assert mean_ci([0.7, 0.7, 0.7])[1] == pytest.approx([0.7, 0.7])


def test_paired_test_switches_on_sample_size():
    rng = np.random.default_rng(0)
    a = rng.normal(0.8, 0.02, 10)
    b = a - 0.05 + rng.normal(0, 0.01, 10)
    r = paired_test(a, b)
    assert r["test"] == "wilcoxon" and r["p_value"] < 0.01
    r = paired_test(a[:3], b[:3])
    assert r["test"] == "paired-t" and r["p_value"] == pytest.approx(
        stats.ttest_rel(a[:3], b[:3]).pvalue
    )
    assert paired_test([0.9, 0.9], [0.9, 0.9])["p_value"] == 1.0

import math

import numpy as np
import pytest

from fcn_gnn.metrics import binary_metrics, confusion, mcc_from_counts


def test_confusion_counts():
    t = np.array([1, 1, 0, 0, 1, 0], dtype=bool)
    p = np.array([1, 0, 0, 1, 1, 0], dtype=bool)
    assert confusion(t, p) == (2, 1, 2, 1)


def test_hand_computed_values():
    # graph A: 4 nodes, 3 correct; graph B: 2 nodes, 1 correct
    ta, pa = np.array([1, 1, 0, 0]), np.array([1, 0, 0, 0])
    tb, pb = np.array([1, 0]), np.array([1, 1])
    m = binary_metrics([ta, tb], [pa, pb])
    # pooled: tp=2 fp=1 tn=2 fn=1
    assert m["accuracy"] == pytest.approx((0.75 + 0.5) / 2)  # paper: mean over graphs
    assert m["accuracy_pooled"] == pytest.approx(4 / 6)
    assert m["precision"] == pytest.approx(2 / 3)
    assert m["recall"] == pytest.approx(2 / 3)
    assert m["f1"] == pytest.approx(2 / 3)
    assert m["balanced_accuracy"] == pytest.approx(0.5 * (2 / 3 + 2 / 3))
    assert m["mcc"] == pytest.approx((2 * 2 - 1 * 1) / math.sqrt(3 * 3 * 3 * 3))
    assert m["prevalence"] == pytest.approx(0.5)
    assert m["predicted_prevalence"] == pytest.approx(0.5)
    assert m["n_graphs"] == 2 and m["n_nodes"] == 6


def test_mean_over_graphs_differs_from_pooled():
    t = [np.ones(10, dtype=bool), np.ones(2, dtype=bool)]
    p = [np.ones(10, dtype=bool), np.zeros(2, dtype=bool)]
    m = binary_metrics(t, p)
    assert m["accuracy"] == pytest.approx(0.5)
    assert m["accuracy_pooled"] == pytest.approx(10 / 12)


def test_degenerate_cases():
    # all-negative labels, constant negative prediction: MCC 0 by convention, accuracy 1
    t = [np.zeros(5, dtype=bool)]
    m = binary_metrics(t, [np.zeros(5, dtype=bool)])
    assert m["accuracy"] == 1.0 and m["mcc"] == 0.0 and m["precision"] == 0.0
    assert m["balanced_accuracy"] == 1.0  # only the negative class is present
    assert mcc_from_counts(5, 0, 5, 0) == 1.0
    assert mcc_from_counts(0, 5, 0, 5) == -1.0


def test_matches_reference_formulas_random():
    rng = np.random.default_rng(3)
    t = [rng.random(50) < 0.3 for _ in range(7)]
    p = [rng.random(50) < 0.4 for _ in range(7)]
    m = binary_metrics(t, p)
    T, P = np.concatenate(t), np.concatenate(p)
    tp, fp = np.sum(T & P), np.sum(~T & P)
    tn, fn = np.sum(~T & ~P), np.sum(T & ~P)
    # MCC as the Pearson correlation of the two binary vectors
    assert m["mcc"] == pytest.approx(np.corrcoef(T.astype(float), P.astype(float))[0, 1])
    assert m["recall"] == pytest.approx(tp / (tp + fn))
    assert m["balanced_accuracy"] == pytest.approx(0.5 * (tp / (tp + fn) + tn / (tn + fp)))
    assert m["accuracy"] == pytest.approx(np.mean([np.mean(a == b) for a, b in zip(t, p, strict=True)]))


def test_errors():
    with pytest.raises(ValueError, match="binary"):
        binary_metrics([np.array([0, 2])], [np.array([0, 1])])
    with pytest.raises(ValueError, match="graphs"):
        binary_metrics([np.array([0, 1])], [])
    with pytest.raises(ValueError, match="entries"):
        binary_metrics([np.array([0, 1])], [np.array([0, 1, 1])])

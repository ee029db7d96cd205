"""Intervals that count what is independent (issue 19 section 5): the bootstrap resamples
independent starts, each start's frames kept together, so frames of one start repeated many
times do not narrow an interval (they do when graphs are resampled)."""

import numpy as np
import pytest
import torch
from torch_geometric.data import Data

from fcn_gnn.evaluate import evaluate_model, start_groups
from fcn_gnn.metrics import binary_metrics, bootstrap_ci, mcc_interval
from fcn_gnn.report import ci_text


def _starts(n_starts=6, frames=5, nodes=40, seed=0):
    """Labels/predictions whose accuracy differs between starts (a start-level effect) and
    only a little between the frames of one start: the situation of a test condition."""
    rng = np.random.default_rng(seed)
    labels, preds, groups = [], [], []
    for s in range(n_starts):
        err = rng.uniform(0.02, 0.3)  # this start's error rate
        for _ in range(frames):
            t = rng.random(nodes) < 0.6
            flip = rng.random(nodes) < err
            labels.append(t)
            preds.append(np.where(flip, ~t, t))
            groups.append(s)
    return labels, preds, groups


def test_repeating_the_frames_of_each_start_does_not_narrow_the_interval_over_starts():
    labels, preds, groups = _starts()
    m1 = binary_metrics(labels, preds, groups=groups)
    k = 10
    rep = lambda x: [v for v in x for _ in range(k)]  # noqa: E731  each frame k times
    mk = binary_metrics(rep(labels), rep(preds), groups=rep(groups))
    assert mk["accuracy"] == pytest.approx(m1["accuracy"])
    assert mk["n_starts"] == m1["n_starts"] == 6 and mk["ci_over"] == "starts"
    w1 = m1["accuracy_ci_high"] - m1["accuracy_ci_low"]
    wk = mk["accuracy_ci_high"] - mk["accuracy_ci_low"]
    assert wk == pytest.approx(w1, rel=1e-9)  # same starts drawn: the same interval
    mc1 = mcc_interval(labels, preds, groups=groups)
    mck = mcc_interval(rep(labels), rep(preds), groups=rep(groups))
    assert mck == pytest.approx(mc1, rel=1e-9)
    # resampling graphs treats the copies as independent: the interval shrinks ~ sqrt(k)
    g1 = np.subtract(*bootstrap_ci([np.mean(t == p) for t, p in zip(labels, preds, strict=True)])[::-1])
    gk = np.subtract(*bootstrap_ci([np.mean(t == p) for t, p in zip(rep(labels), rep(preds), strict=True)])[::-1])
    assert gk < 0.5 * g1
    # and an interval over starts is wider than the one over the graphs of those starts
    assert w1 > g1


def test_one_start_gives_no_interval_and_the_table_says_so():
    labels, preds, groups = _starts(n_starts=1)
    m = binary_metrics(labels, preds, groups=groups)
    assert m["accuracy_ci_low"] is None and m["n_starts"] == 1
    assert mcc_interval(labels, preds, groups=groups) == [None, None]
    assert ci_text([None, None], "starts") == "[n/a]"
    assert ci_text([0.9, 0.95], "starts") == "[0.900, 0.950]"
    assert ci_text([0.9, 0.95], "graphs").endswith("†")


def test_over_graphs_reproduces_the_committed_bootstrap():
    """Without starts the resampling is the one of the rows committed before (same draws)."""
    labels, preds, _ = _starts()
    acc = np.array([np.mean(t == p) for t, p in zip(labels, preds, strict=True)])
    rng = np.random.default_rng(0)
    means = acc[rng.integers(0, acc.size, size=(2000, acc.size))].mean(1)
    lo, hi = bootstrap_ci(acc)
    assert lo == pytest.approx(np.quantile(means, 0.025), abs=1e-12)
    assert hi == pytest.approx(np.quantile(means, 0.975), abs=1e-12)
    m = binary_metrics(labels, preds)
    assert m["ci_over"] == "graphs" and m["n_starts"] is None


def test_evaluate_model_groups_graphs_by_their_start():
    labels, preds, groups = _starts(n_starts=3, frames=4)
    graphs = [Data(y=torch.tensor(t, dtype=torch.float32), seed=torch.tensor([10 + g]),
                   packing_seed=torch.tensor([10 + g])) for t, g in zip(labels, groups, strict=True)]
    assert start_groups(graphs) == [(10 + g, 10 + g) for g in groups]
    m = evaluate_model(list(preds), graphs)
    assert m["ci_over"] == "starts" and m["n_starts"] == 3
    assert [m["accuracy_ci_low"], m["accuracy_ci_high"]] == list(
        bootstrap_ci([np.mean(t == p) for t, p in zip(labels, preds, strict=True)],
                     groups=groups))
    bare = [Data(y=torch.tensor(t, dtype=torch.float32)) for t in labels]
    assert start_groups(bare) is None
    assert evaluate_model(list(preds), bare)["ci_over"] == "graphs"


def test_group_labels_must_match_the_graphs():
    labels, preds, groups = _starts(n_starts=2)
    with pytest.raises(ValueError, match="start labels"):
        binary_metrics(labels, preds, groups=groups[:-1])

"""Intervals that count what is independent (issue 19 section 5): the bootstrap resamples
independent starts, each start's frames kept together, so frames of one start repeated many
times do not narrow an interval (they do when graphs are resampled)."""

import numpy as np
import pytest
import torch
from torch_geometric.data import Data

from fcn_gnn.evaluate import evaluate_model, start_groups
from fcn_gnn.metrics import (
    binary_metrics,
    bootstrap_ci,
    confusion_by_graph,
    mcc_interval,
    paired_mcc,
    pooled_mcc,
)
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


def test_paired_mcc_resamples_starts_and_keeps_the_graph_draws():
    """The paired MCC interval (two predictions of the same graphs, one resampling): over
    graphs it is the committed half-turn bootstrap (the same draws); over starts, repeating
    each start's frames leaves it unchanged; with one start there is none."""
    labels, preds, groups = _starts()
    other = [np.where(np.random.default_rng(k).random(t.size) < 0.05, ~p, p)
             for k, (t, p) in enumerate(zip(labels, preds, strict=True))]
    r = paired_mcc(labels, preds, other)
    a, b = confusion_by_graph(labels, preds), confusion_by_graph(labels, other)
    idx = np.random.default_rng(0).integers(0, len(a), size=(2000, len(a)))
    d = pooled_mcc(b[idx].sum(1)) - pooled_mcc(a[idx].sum(1))
    assert r["delta_ci"] == [float(np.quantile(d, 0.025)), float(np.quantile(d, 0.975))]
    assert r["mcc_a"] == pytest.approx(binary_metrics(labels, preds)["mcc"], abs=1e-12)
    assert r["mcc_a_ci"] == mcc_interval(labels, preds)
    k = 4
    rep = lambda x: [v for v in x for _ in range(k)]  # noqa: E731
    s1 = paired_mcc(labels, preds, other, groups=groups)
    sk = paired_mcc(rep(labels), rep(preds), rep(other), groups=rep(groups))
    assert sk["delta_ci"] == pytest.approx(s1["delta_ci"], rel=1e-9)
    assert s1["mcc_b_ci"] == mcc_interval(labels, other, groups=groups)
    one = paired_mcc(labels[:5], preds[:5], other[:5], groups=groups[:5])
    assert one["delta_ci"] == [None, None] and one["delta"] == pytest.approx(
        one["mcc_b"] - one["mcc_a"])
    m = binary_metrics(labels, preds, groups=groups, mcc_ci=True)
    assert m["mcc_ci"] == mcc_interval(labels, preds, groups=groups)
    assert list(m)[-1] == "mcc_ci" and "mcc_ci" not in binary_metrics(labels, preds)


def _coverage(n, trials=300):
    """Fraction of draws of ``n`` normal start means whose bootstrap interval holds 0."""
    from fcn_gnn.metrics import bootstrap_ci

    rng = np.random.default_rng(0)
    return np.mean([lo <= 0.0 <= hi for lo, hi in
                    (bootstrap_ci(rng.normal(0.0, 1.0, n), seed=t) for t in range(trials))])


def test_the_documented_coverage_of_the_bootstrap_over_few_starts():
    """docs/studies.md says the nominal 95 % interval over starts covers about 80 % with 4
    starts and about 94 % with 80 (scripts/results/bootstrap_coverage.py): the same draws of
    normal start means, fewer trials."""
    four, eighty = _coverage(4), _coverage(80)
    assert 0.70 < four < 0.88 and 0.90 < eighty < 0.98 and four < eighty - 0.05


def test_tables_mark_intervals_over_few_starts():
    """An interval over 2 or 3 starts covers the mean in about half or three quarters of draws
    (scripts/results/bootstrap_coverage.py): tables mark it ‡; 4 starts and more unmarked,
    intervals over graphs †, none [n/a]."""
    from fcn_gnn.report import FEW_STARTS, ci_text, row_ci

    ci = [0.99, 0.995]
    assert FEW_STARTS == 4
    assert ci_text(ci, "starts", 3, 2).endswith("‡") and ci_text(ci, "starts", 3, 3).endswith("‡")
    assert ci_text(ci, "starts", 3, 4) == "[0.990, 0.995]"
    assert ci_text(ci, "starts") == "[0.990, 0.995]"  # rows without n_starts: unmarked
    assert ci_text(ci, "graphs", 3, 2).endswith("†") and ci_text(None, "starts") == "[n/a]"
    row = {"accuracy_ci": ci, "mcc_ci": [0.9, 0.95], "ci_over": "starts", "n_starts": 2}
    assert row_ci(row, digits=4) == "[0.9900, 0.9950]‡"
    assert row_ci({**row, "n_starts": 80}, "mcc_ci") == "[0.900, 0.950]"

    assert 0.35 < _coverage(2) < 0.65  # the documented 51 %

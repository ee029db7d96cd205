"""Baselines on synthetic disk configurations with known labelling rules.

``synthetic_frame`` builds a random bidisperse configuration and labels its contacts with a
rule computed here by brute force (``fcn_env.graph.pairs_reference``), independently of the
dataset's own overlap computation.
"""

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from fcn_env import SimConfig
from fcn_env.graph import pairs_reference
from fcn_gnn.baselines import GapExact, GapFitted, Majority, make_baselines
from fcn_gnn.dataset import frame_to_data
from fcn_gnn.metrics import binary_metrics

torch.set_num_threads(1)


def synthetic_frame(rng, n=60, phi=0.5, threshold=None, shift=0.37, size_ratio=1.4):
    """Random disks; contact (i,j) is frictional iff overlap > threshold(a_i, a_j).

    ``threshold``: float, or a callable of the two radii arrays (default 0.4, about the
    median overlap of these random disks, so that labels are far from constant).
    """
    radii = np.where(np.arange(n) < n // 2, 1.0, size_ratio)
    L = float(np.sqrt(np.pi * np.sum(radii**2) / phi))
    pos = rng.uniform(0, L, size=(n, 2))
    pairs, _, _, r = pairs_reference(pos, radii, (L, L), shift, max_gap=1e-9)
    ov = radii[pairs[:, 0]] + radii[pairs[:, 1]] - r
    keep = ov > 0
    pairs, ov = pairs[keep], ov[keep]
    if threshold is None:
        threshold = 0.4
    thr = threshold(radii[pairs[:, 0]], radii[pairs[:, 1]]) if callable(threshold) else threshold
    states = np.where(ov > thr, 2, 1).astype(np.int8)
    labels = np.zeros(n, dtype=np.int8)
    labels[pairs[states >= 2].ravel()] = 1
    return SimpleNamespace(positions=pos, radii=radii, angles=np.zeros(n), box=np.array([L, L]),
                           shift=shift, strain=0.1, shear_rate=1.0, stress=np.zeros((2, 2)),
                           contact_pairs=pairs, contact_states=states,
                           normal_forces=ov, tangential_forces=np.zeros((len(ov), 2)),
                           node_labels=labels, packing_seed=-1)


def synthetic_graphs(n_graphs, seed=0, kn=1000.0, f0=400.0, n=60, threshold=None,
                     noise_sigma=0.0, mu_s=0.5, contact_law="lfdem", **kw):
    """Graphs labelled by the CLM rule F_N > f0 (unless ``threshold`` is given), with
    F_N = kn * (a_i + a_j)/2 * overlap ("lfdem") or kn * overlap ("unscaled")."""
    cfg = SimConfig(n_particles=n, kn=kn, critical_load=f0, mu_s=mu_s, contact_law=contact_law)
    rng = np.random.default_rng(seed)
    if threshold is not None:
        thr = threshold
    elif contact_law == "lfdem":
        thr = lambda ai, aj: f0 / (kn * 0.5 * (ai + aj))  # noqa: E731
    else:
        thr = f0 / kn
    out = []
    for k in range(n_graphs):
        fr = synthetic_frame(rng, n=n, threshold=thr, **kw)
        out.append(frame_to_data(fr, cfg, noise_sigma=noise_sigma, rng=np.random.default_rng(k),
                                 seed=seed * 1000 + k, frame_index=0))
    return out


def score(model, graphs):
    return binary_metrics([g.y.numpy() > 0.5 for g in graphs], [model.predict(g) for g in graphs])


@pytest.mark.parametrize("law", ["lfdem", "unscaled"])
def test_gap_exact_reproduces_clm_labels(law):
    graphs = synthetic_graphs(5, seed=1, contact_law=law)
    prev = np.mean(np.concatenate([g.y.numpy() for g in graphs]))
    assert 0.1 < prev < 0.95  # the test is not trivial
    m = score(GapExact(), graphs)
    assert m["accuracy"] == 1.0 and m["mcc"] == 1.0


def test_gap_exact_follows_the_contact_law_of_the_data():
    """Labels made with the abar-scaled law are not reproduced by the unscaled rule: the
    baseline must read the law from the graph, not assume one."""
    graphs = synthetic_graphs(5, seed=1, contact_law="lfdem")
    for g in graphs:
        g.lfdem = torch.zeros_like(g.lfdem)
    assert score(GapExact(), graphs)["accuracy"] < 0.99


def test_gap_exact_uses_the_graph_kn_and_f0():
    graphs = synthetic_graphs(3, seed=2, kn=1000.0, f0=400.0)
    for g in graphs:  # pretend a 2x larger critical load: fewer frictional contacts predicted
        g.F0 = g.F0 * 2
    m = score(GapExact(), graphs)
    assert m["recall"] < 0.95 and m["precision"] == 1.0


def test_gap_exact_frictionless_and_zero_f0():
    g0 = synthetic_graphs(2, seed=3, f0=0.0)  # F0 = 0: any overlap is frictional
    assert score(GapExact(), g0)["accuracy"] == 1.0
    assert all(GapExact().predict(g).sum() == (g.y.numpy() > 0).sum() for g in g0)
    g1 = synthetic_graphs(2, seed=3, f0=0.0, mu_s=0.0)  # no friction: nothing is frictional
    assert not any(GapExact().predict(g).any() for g in g1)


def test_gap_fitted_recovers_unknown_threshold():
    train = synthetic_graphs(6, seed=4, contact_law="unscaled")
    test = synthetic_graphs(4, seed=5, contact_law="unscaled")
    b = GapFitted().fit(train)
    for thr in b.thresholds[0.0]:
        assert thr == pytest.approx(0.4, abs=0.05)
    assert score(b, test)["mcc"] > 0.97


def test_gap_fitted_per_size_class_beats_single_threshold():
    def rule(ai, aj):  # radius-dependent threshold, e.g. a radius-scaled spring
        return 0.1 * (ai + aj) ** 2

    train = synthetic_graphs(6, seed=6, threshold=rule)
    test = synthetic_graphs(4, seed=7, threshold=rule)
    per_class = GapFitted().fit(train)
    single = GapFitted(max_radii=1).fit(train)  # 2 radii > 1: a single class
    assert len(per_class.thresholds[0.0]) == 3 and len(single.thresholds[0.0]) == 1
    m_pc, m_single = score(per_class, test)["mcc"], score(single, test)["mcc"]
    assert m_pc > 0.97
    assert m_pc > m_single + 0.02
    # true thresholds (1,1) -> 0.4, (1,1.4) -> 0.576, (1.4,1.4) -> 0.784; each fitted one in
    # the interval the training nodes allow
    _assert_mcc_optimal(per_class.thresholds[0.0], train, [0.4, 0.576, 0.784])


def test_gap_fitted_only_sees_training_graphs():
    train = synthetic_graphs(4, seed=8, f0=300.0)  # thresholds 0.3/abar
    test = synthetic_graphs(4, seed=9, f0=900.0)   # thresholds 0.9/abar
    b = GapFitted().fit(train)
    _assert_mcc_optimal(b.thresholds[0.0], train, 0.3 / np.array([1.0, 1.2, 1.4]))
    assert score(b, test)["precision"] < 0.95  # it cannot know the test condition's F0
    assert score(GapExact(), test)["accuracy"] == 1.0


def _assert_mcc_optimal(thresholds, graphs, truth):
    """What the fit guarantees: one threshold per size-pair class ((1,1), (1,1.4), (1.4,1.4)),
    each in the interval [lo, hi) of thresholds that label every training node right (node-level
    MCC 1), given the true thresholds of the other classes: lo = the largest overlap of that
    class at a node labelled 0, hi = the smallest at a node labelled 1 by that class alone (the
    true threshold lies in it too).  The fit tries the midpoints of 256 quantiles of each
    class's overlaps, so it finds such a threshold when the interval holds one of them (these
    intervals are 0.0024 to 0.11 a wide, where atol 0.06 let one constant pass all classes)."""
    truth = np.asarray(truth, dtype=np.float64)
    node_max, labels = [], []
    for g in graphs:
        ei = g.edge_index.numpy()
        cls = (g.radius.numpy()[ei] > 1.2).sum(0)  # 0, 1 or 2 large disks in the pair
        m = np.full((g.num_nodes, 3), -np.inf)
        np.maximum.at(m, (ei[0], cls), g.overlap.numpy().astype(np.float64))
        node_max.append(m)
        labels.append(g.y.numpy() > 0.5)
    m, y = np.concatenate(node_max), np.concatenate(labels)
    thresholds = np.asarray(thresholds)
    assert thresholds.shape == (3,), thresholds
    for c in range(3):
        other = [d for d in range(3) if d != c]
        by_others = (m[:, other] > truth[other]).any(1)
        v = m[:, c]
        lo, hi = v[~y & np.isfinite(v)].max(), v[y & ~by_others].min()
        assert lo <= truth[c] < hi  # the synthetic labels follow the rule
        assert lo <= thresholds[c] < hi, (c, lo, thresholds[c], hi)


def test_noise_degrades_exact_rule_and_fitted_keeps_per_level_thresholds():
    clean = synthetic_graphs(3, seed=10)
    noisy = synthetic_graphs(3, seed=10, noise_sigma=0.1)
    # the noisy graph is built from moved positions: same labels, different overlaps
    assert torch.equal(clean[0].y, noisy[0].y)
    assert not torch.allclose(clean[0].pos, noisy[0].pos)
    assert score(GapExact(), noisy)["accuracy"] < 0.99
    b = GapFitted().fit(clean + noisy)
    assert set(b.thresholds) == {0.0, 0.1}
    assert score(b, clean)["mcc"] > 0.97


def test_majority():
    graphs = synthetic_graphs(3, seed=11, f0=50.0)  # low threshold: mostly frictional
    prev = np.mean(np.concatenate([g.y.numpy() for g in graphs]))
    b = Majority().fit(graphs)
    assert b.label == (prev > 0.5)
    p = b.predict(graphs[0])
    assert p.shape == (graphs[0].num_nodes,) and np.all(p == b.label)
    with pytest.raises(RuntimeError):
        Majority().predict(graphs[0])


def test_make_baselines_names_and_errors():
    graphs = synthetic_graphs(2, seed=12)
    bs = make_baselines(["gap_exact", "gap_fitted", "majority"], graphs)
    assert list(bs) == ["gap_exact", "gap_fitted", "majority"]
    with pytest.raises(ValueError, match="unknown baseline 'nope'.*allowed"):
        make_baselines(["nope"], graphs)


@pytest.mark.parametrize("noise", [0.0, 0.02])
def test_half_turn_data_keeps_labels_pairs_and_gaps(noise):
    """The half-turned graph (data.half_turn_augment) has the same particles and labels, the
    same pairs at the same distances with reversed separations, the same edge labels per pair
    (looked up again), and the exact rule finds the same labels on it (clean data)."""
    from fcn_gnn.dataset import half_turn_data

    rng = np.random.default_rng(4)
    fr = synthetic_frame(rng, n=60, phi=0.6)
    cfg = SimConfig(n_particles=60)
    g = frame_to_data(fr, cfg, noise_sigma=noise, rng=np.random.default_rng(1),
                      edge_features="paper+gap")
    h = half_turn_data(g, edge_features="paper+gap")
    assert torch.equal(h.y, g.y) and torch.equal(h.radius, g.radius)
    assert float(h.noise_sigma) == float(g.noise_sigma) and float(h.phi) == float(g.phi)

    def by_pair(d):
        ei = d.edge_index.numpy().T
        return {(int(a), int(b)): (d.edge_attr[k].numpy(), float(d.edge_y[k]))
                for k, (a, b) in enumerate(ei)}

    a, b = by_pair(g), by_pair(h)
    assert a.keys() == b.keys() and len(a) > 50
    for p, (fa, ya) in a.items():
        fb, yb = b[p]
        np.testing.assert_allclose(fb[[0, 5]], fa[[0, 5]], atol=1e-5)  # r, gap
        np.testing.assert_allclose(fb[1:5], -fa[1:5], atol=1e-5)  # dx, dy, sin, cos
        assert ya == yb
    if noise == 0.0:
        rule = make_baselines(["gap_exact"], [g])["gap_exact"]
        np.testing.assert_array_equal(rule.predict(h), rule.predict(g))

import numpy as np
import pytest
import torch
from test_baselines import synthetic_graphs
from torch_geometric.loader import DataLoader
from torch_geometric.nn import DeepGCNLayer, GENConv

from fcn_gnn.model import DeepGCN

torch.set_num_threads(1)


def _count(m):
    return sum(p.numel() for p in m.parameters())


def test_structure_and_output_shape():
    torch.manual_seed(0)
    g = synthetic_graphs(1, seed=0)[0]
    m = DeepGCN(node_dim=1, edge_dim=5)
    assert m.hparams["hidden"] == 64 and m.hparams["num_layers"] == 2  # paper defaults
    assert len(m.layers) == 2
    for layer in m.layers:
        assert isinstance(layer, DeepGCNLayer) and layer.block == "res+"
        assert isinstance(layer.conv, GENConv)
        assert isinstance(layer.norm, torch.nn.LayerNorm)
        assert isinstance(layer.act, torch.nn.ReLU)
        # softmax aggregation with a learnable temperature
        assert type(layer.conv.aggr_module).__name__ == "SoftmaxAggregation"
        assert layer.conv.aggr_module.learn
    out = m(g.x, g.edge_index, g.edge_attr)
    assert out.shape == (g.num_nodes,)
    m.reset_parameters()  # must not crash (DeepGCNLayer with norm=None would)


def test_every_size_is_a_constructor_argument():
    base = DeepGCN(1, 5, hidden=16, num_layers=2)
    assert _count(DeepGCN(1, 5, hidden=32, num_layers=2)) > _count(base)
    assert _count(DeepGCN(1, 5, hidden=16, num_layers=4)) > _count(base)
    assert _count(DeepGCN(1, 5, hidden=16, num_layers=2, mlp_layers=3)) > _count(base)
    assert _count(DeepGCN(1, 6, hidden=16)) > _count(base)
    m = DeepGCN(2, 6, hidden=8, num_layers=3, aggr="mean", out_dim=3)
    assert len(m.layers) == 3
    g = synthetic_graphs(1, seed=1)[0]
    x = torch.cat([g.x, g.x], 1)
    e = torch.cat([g.edge_attr, g.edge_attr[:, :1]], 1)
    assert m(x, g.edge_index, e).shape == (g.num_nodes, 3)


def test_temperature_is_learned():
    torch.manual_seed(0)
    graphs = synthetic_graphs(2, seed=2)
    m = DeepGCN(1, 5, hidden=16)
    t0 = [float(layer.conv.aggr_module.t) for layer in m.layers]
    opt = torch.optim.Adam(m.parameters(), lr=0.05)
    for g in graphs * 3:
        loss = torch.nn.functional.binary_cross_entropy_with_logits(
            m(g.x, g.edge_index, g.edge_attr), g.y)
        opt.zero_grad()
        loss.backward()
        opt.step()
    t1 = [float(layer.conv.aggr_module.t) for layer in m.layers]
    assert t0 != t1
    assert not DeepGCN(1, 5, learn_t=False).layers[0].conv.aggr_module.learn


def test_invalid_arguments_name_the_parameter():
    with pytest.raises(ValueError, match="hidden=0"):
        DeepGCN(1, 5, hidden=0)
    with pytest.raises(ValueError, match="aggr='median'.*allowed"):
        DeepGCN(1, 5, aggr="median")
    with pytest.raises(ValueError, match="dropout"):
        DeepGCN(1, 5, dropout=1.5)
    m = DeepGCN(1, 5, hidden=8)
    g = synthetic_graphs(1, seed=3)[0]
    with pytest.raises(ValueError, match="expects 5 edge features, got 4"):
        m(g.x, g.edge_index, g.edge_attr[:, :4])


def test_standardisation_is_fitted_and_saved():
    graphs = synthetic_graphs(2, seed=4)
    m = DeepGCN(1, 5, hidden=8, standardize=True)
    m.fit_scaler(graphs)
    e = torch.cat([g.edge_attr for g in graphs])
    torch.testing.assert_close(m.edge_mean, e.mean(0), atol=1e-5, rtol=1e-5)
    sd = m.state_dict()
    assert "edge_std" in sd and "node_mean" in sd
    m2 = DeepGCN(1, 5, hidden=8, standardize=True)
    m2.load_state_dict(sd)
    torch.testing.assert_close(m2.edge_std, m.edge_std)


def test_learns_the_overlap_rule_with_gap_feature():
    """With the surface gap as an edge feature and standardisation, a small network fits the
    CLM rule on synthetic graphs far above the majority class."""
    torch.manual_seed(0)
    from fcn_gnn.dataset import frame_to_data  # noqa: F401  (graphs come from it)

    train = synthetic_graphs(12, seed=5, n=60)
    for g in train:  # append the gap h = r - a_i - a_j (negative = overlap)
        g.edge_attr = torch.cat([g.edge_attr, -g.overlap.float()[:, None]], 1)
    m = DeepGCN(1, 6, hidden=32, standardize=True, dropout=0.0)
    m.fit_scaler(train)
    opt = torch.optim.Adam(m.parameters(), lr=0.005)
    loss_fn = torch.nn.BCEWithLogitsLoss()
    for _ in range(60):
        for b in DataLoader(train[:10], batch_size=5, shuffle=True):
            loss = loss_fn(m(b.x, b.edge_index, b.edge_attr), b.y)
            opt.zero_grad()
            loss.backward()
            opt.step()
    m.eval()
    correct = total = 0
    ys = []
    for g in train[10:]:
        p = m(g.x, g.edge_index, g.edge_attr) > 0
        correct += int((p.float() == g.y).sum())
        total += g.num_nodes
        ys.append(g.y)
    prev = float(torch.cat(ys).mean())
    acc = correct / total
    assert acc > max(prev, 1 - prev) + 0.1, (acc, prev)
    assert acc > 0.9


# ---------------------------------------------------------------------------- gap_rbf encoder
def gap_graphs(n_graphs, seed=0, n=60, deg=3, thr=1e-4):
    """Graphs with the paper's inputs only (node [a]; edges [r, dx, dy, sin, cos], float32)
    whose node label is the CLM rule at the paper's scale: a pair is frictional iff its overlap
    exceeds thr / abar (F0 / (kn abar), thr = 1e-4 as at sigma/sigma0 = 10).  Half the pairs
    are in contact with overlaps ~ Exp(thr), the others have gaps up to 0.5 a."""
    from torch_geometric.data import Data

    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_graphs):
        a = rng.choice([1.0, 1.4], size=n)
        m = n * deg // 2
        i = rng.integers(0, n, size=4 * m)
        j = rng.integers(0, n, size=4 * m)
        keep = i < j
        pairs = np.unique(np.stack([i[keep], j[keep]], 1), axis=0)[:m]
        i, j = pairs[:, 0], pairs[:, 1]
        contact = rng.random(len(i)) < 0.5
        h = np.where(contact, -rng.exponential(thr, len(i)), rng.uniform(1e-3, 0.5, len(i)))
        abar = 0.5 * (a[i] + a[j])
        fr = -h > thr / abar
        y = np.zeros(n)
        y[i[fr]] = y[j[fr]] = 1
        r = a[i] + a[j] + h
        th = rng.uniform(0, 2 * np.pi, len(i))
        dx, dy = r * np.cos(th), r * np.sin(th)
        ea = np.concatenate([np.stack([r, dx, dy, dy / r, dx / r], 1),
                             np.stack([r, -dx, -dy, -dy / r, -dx / r], 1)])
        ei = np.concatenate([pairs, pairs[:, ::-1]]).T
        out.append(Data(x=torch.tensor(a[:, None], dtype=torch.float32),
                        edge_index=torch.as_tensor(ei.copy()),
                        edge_attr=torch.tensor(ea, dtype=torch.float32),
                        y=torch.tensor(y, dtype=torch.float32), gap=torch.as_tensor(h)))
    return out


def _fit_and_score(model, train, test, epochs):
    opt = torch.optim.Adam(model.parameters(), lr=0.005)
    loss_fn = torch.nn.BCEWithLogitsLoss()
    for _ in range(epochs):
        for b in DataLoader(train, batch_size=4, shuffle=True):
            loss = loss_fn(model(b.x, b.edge_index, b.edge_attr), b.y)
            opt.zero_grad()
            loss.backward()
            opt.step()
    model.eval()
    with torch.no_grad():
        correct = sum(int(((model(g.x, g.edge_index, g.edge_attr) > 0).float() == g.y).sum())
                      for g in test)
    return correct / sum(g.num_nodes for g in test)


def test_gap_encoder_computes_the_float64_surface_gap():
    g = gap_graphs(1, seed=7)[0]
    m = DeepGCN(1, 5, hidden=8, edge_encoder="gap_rbf")
    h, a_src, a_dst = m.edge_encoder.gap(g.x, g.edge_index, g.edge_attr)
    assert h.dtype == torch.float64
    want = torch.cat([g.gap, g.gap])
    # r is float32 (eps(2.8) = 2.4e-7); the subtraction adds no error of its own
    assert float((h - want).abs().max()) < 3e-7
    torch.testing.assert_close(a_src + a_dst, (g.edge_attr[:, 0].double() - want), atol=3e-7,
                               rtol=0)


def test_gap_rbf_learns_the_paper_scale_rule_from_the_paper_inputs():
    """From r and the radii alone, the gap encoder resolves a 1e-4 a overlap threshold; the
    paper's linear encoder on the same inputs stays far below (the diagnosis of the 0.80)."""
    train, test = gap_graphs(12, seed=1), gap_graphs(4, seed=2)
    prev = float(torch.cat([g.y for g in test]).mean())
    torch.manual_seed(0)
    gap = _fit_and_score(DeepGCN(1, 5, hidden=16, dropout=0.0, edge_encoder="gap_rbf"),
                         train, test, epochs=25)
    torch.manual_seed(0)
    lin = _fit_and_score(DeepGCN(1, 5, hidden=16, dropout=0.0, standardize=False),
                         train, test, epochs=25)
    assert 0.3 < prev < 0.8, prev
    assert gap > 0.97, (gap, lin, prev)
    assert lin < gap - 0.1, (gap, lin, prev)


def test_gap_rbf_options_and_errors():
    m = DeepGCN(1, 5, hidden=8, edge_encoder="gap_rbf", num_rbf=0, edge_mlp_layers=1,
                raw_edge_features=False)
    # [u, a_src + a_dst, |a_src - a_dst|] -> hidden, one linear layer
    assert m.edge_encoder.mlp[0].in_features == 3 and len(m.edge_encoder.mlp) == 1
    big = DeepGCN(1, 5, hidden=8, edge_encoder="gap_rbf", num_rbf=16, edge_hidden=24)
    assert big.edge_encoder.mlp[0].in_features == 1 + 16 + 2 + 5
    assert big.edge_encoder.mlp[0].out_features == 24
    assert big.hparams["num_rbf"] == 16 and big.hparams["edge_encoder"] == "gap_rbf"
    assert "num_rbf" not in DeepGCN(1, 5).hparams  # the linear model's kwargs are unchanged
    g = gap_graphs(1, seed=3)[0]
    for mm in (m, big):
        assert mm(g.x, g.edge_index, g.edge_attr).shape == (g.num_nodes,)
    with pytest.raises(ValueError, match="edge_encoder='rbf' is invalid.*allowed"):
        DeepGCN(1, 5, edge_encoder="rbf")
    with pytest.raises(ValueError, match="gap_scale=0 is invalid"):
        DeepGCN(1, 5, edge_encoder="gap_rbf", gap_scale=0)
    with pytest.raises(ValueError, match="gap_transform='log' is invalid"):
        DeepGCN(1, 5, edge_encoder="gap_rbf", gap_transform="log")
    with pytest.raises(ValueError, match="r_index=5 is invalid.*\\[0, 5\\)"):
        DeepGCN(1, 5, edge_encoder="gap_rbf", r_index=5)
    with pytest.raises(ValueError, match="rbf_min=2.0, rbf_max=1.0"):
        DeepGCN(1, 5, edge_encoder="gap_rbf", rbf_min=2.0, rbf_max=1.0)

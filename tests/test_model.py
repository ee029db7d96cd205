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

"""Batched inference (issue 20 item 4): ``DeepGCN.infer`` / ``softmax_aggregate`` compute the
model's ``forward`` (to float32 round-off), and ``concat_logits`` evaluates a batch of any size
in pieces of at most ``CHUNK_EDGES`` edges with labels independent of the batch size."""

from pathlib import Path

import numpy as np
import pytest
import torch
from torch_geometric.nn.aggr import SoftmaxAggregation

from fcn_env.packing import random_packing
from fcn_gnn import FCNPredictor
from fcn_gnn.inference import CHUNK_EDGES, batch_chunks, concat_logits
from fcn_gnn.model import DeepGCN, softmax_aggregate

torch.set_num_threads(1)

ROOT = Path(__file__).resolve().parents[1]
COMMITTED = ROOT / "results/phi_sigma/models/train_phi0.7_stress10__paper"


def _graphs(pred, n_graphs, n=100, seed=0):
    """Graphs of one random packing (phi 0.78) with the radii grown by 0-0.3 % per particle
    (a different growth and Lees-Edwards shift per graph), so that both labels occur."""
    from types import SimpleNamespace

    rng = np.random.default_rng(seed)
    radii = np.where(np.arange(n) < n // 2, 1.0, 1.4)
    box = np.full(2, float(np.sqrt(np.pi * np.sum(radii**2) / 0.78)))
    pos = random_packing(radii, tuple(box), rng)
    out = []
    for _ in range(n_graphs):
        grown = radii * (1.0 + rng.uniform(0.0, 3e-3, n))
        x, ei, ea = pred.inputs(pos, grown, box, float(rng.uniform(0.0, box[0])))
        out.append(SimpleNamespace(x=x, edge_index=ei, edge_attr=ea))
    return out


@pytest.fixture(scope="module")
def committed():
    pred = FCNPredictor.load(COMMITTED)
    return pred, _graphs(pred, 12)


def test_infer_equals_forward_on_the_committed_model(committed):
    pred, graphs = committed
    m = pred.model
    for g in graphs[:3]:
        with torch.no_grad():
            want = m(g.x, g.edge_index, g.edge_attr)
        got = m.infer(g.x, g.edge_index, g.edge_attr)
        torch.testing.assert_close(got, want, rtol=1e-5, atol=2e-5)
        assert torch.equal(got > 0, want > 0)
        # the in-place RBF branch (no autograd) is the same arithmetic: bitwise equal
        with torch.enable_grad():
            e_grad = m.edge_encoder(g.x, g.edge_index, g.edge_attr, g.edge_attr)
        with torch.no_grad():
            e_fast = m.edge_encoder(g.x, g.edge_index, g.edge_attr, g.edge_attr)
        assert torch.equal(e_grad.detach(), e_fast)
    labels = np.concatenate([lg > 0 for lg in pred.logits_graphs(graphs)])
    assert 0.05 < labels.mean() < 0.95  # both labels occur: the comparison means something


def test_every_batch_size_gives_the_labels_of_batch_1(committed):
    pred, graphs = committed
    one = pred.logits_graphs(graphs, batch_size=1)
    for bs in (2, 5, 8, 12, 64):
        got = pred.logits_graphs(graphs, batch_size=bs)
        for a, b in zip(one, got, strict=True):
            np.testing.assert_array_equal(a > 0, b > 0)
            np.testing.assert_allclose(b, a, rtol=1e-5, atol=2e-5)


def test_a_large_batch_is_evaluated_in_pieces_of_at_most_chunk_edges(committed):
    pred, graphs = committed
    calls = []

    class Recorder(torch.nn.Module):
        def infer(self, x, edge_index, edge_attr):
            calls.append(int(edge_index.shape[1]))
            return pred.model.infer(x, edge_index, edge_attr)

    many = graphs * (2 * CHUNK_EDGES // sum(int(g.edge_index.shape[1]) for g in graphs) + 1)
    got = concat_logits(Recorder(), many, "cpu", batch_size=len(many))
    assert len(calls) >= 3 and max(calls) <= CHUNK_EDGES
    assert sum(calls) == sum(int(g.edge_index.shape[1]) for g in many)
    ref = pred.logits_graphs(graphs, batch_size=1)
    for k, lg in enumerate(got):
        np.testing.assert_array_equal(lg > 0, ref[k % len(graphs)] > 0)


def test_batch_chunks_cover_in_order_within_both_limits():
    sizes = [5, 7, 3, 20, 1, 1, 1, 9]
    ch = batch_chunks(sizes, batch_size=3, max_edges=12)
    assert [k for s, e in ch for k in range(s, e)] == list(range(len(sizes)))
    for s, e in ch:
        assert e - s <= 3 and (e - s == 1 or sum(sizes[s:e]) <= 12)
    assert ch == [(0, 2), (2, 3), (3, 4), (4, 7), (7, 8)]  # 20 > 12 alone in its piece
    assert batch_chunks([], 8) == []
    for bad in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match="batch_size"):
            batch_chunks(sizes, bad)


@pytest.mark.parametrize("learn", [True, False])
def test_softmax_aggregate_equals_pyg_on_unsorted_edges_and_isolated_nodes(learn):
    """Against PyG's own SoftmaxAggregation of the GENConv message (the reference)."""
    g = torch.Generator().manual_seed(1)
    n, n_e, c = 30, 200, 8
    h, e = torch.randn(n, c, generator=g), torch.randn(n_e, c, generator=g)
    src = torch.randint(0, n, (n_e,), generator=g)
    dst = torch.randint(0, n - 5, (n_e,), generator=g)  # nodes n-5..n-1 receive no edge
    agg = SoftmaxAggregation(t=1.7, learn=learn)
    msg = (h[src] + e).relu() + 1e-7
    with torch.no_grad():
        want = agg(msg, dst, dim_size=n)
    got = softmax_aggregate(h, src, dst, e, agg.t, 1e-7)
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-6)
    assert torch.equal(got[-5:], torch.zeros(5, c))


def test_infer_falls_back_to_genconv_for_other_aggregations_and_refuses_train_mode():
    torch.manual_seed(0)
    m = DeepGCN(1, 5, hidden=8, aggr="powermean", learn_p=True).eval()
    x = torch.rand(20, 1) + 1.0
    ei = torch.randint(0, 20, (2, 60))
    ea = torch.randn(60, 5)
    with torch.no_grad():
        want = m(x, ei, ea)
    torch.testing.assert_close(m.infer(x, ei, ea), want, rtol=1e-5, atol=1e-6)
    with pytest.raises(RuntimeError, match="eval mode"):
        m.train().infer(x, ei, ea)


def test_two_threads_give_the_logits_of_one_and_restore_the_thread_count(committed):
    """With torch at 2 threads the pieces run on 2 Python threads of one torch thread each:
    the logits are bitwise those of 1 thread (each piece is computed alone either way), the
    pieces really ran on two threads, and torch's thread count is 2 again afterwards, also when
    a piece raises."""
    import threading

    pred, graphs = committed
    many = graphs * 4
    one = concat_logits(pred.model, many, "cpu", batch_size=2)
    seen = set()

    class Recorder(torch.nn.Module):
        def infer(self, x, edge_index, edge_attr):
            seen.add((threading.get_ident(), torch.get_num_threads()))
            return pred.model.infer(x, edge_index, edge_attr)

    torch.set_num_threads(2)
    try:
        two = concat_logits(Recorder(), many, "cpu", batch_size=2)
        assert torch.get_num_threads() == 2
        assert {n for _, n in seen} == {1} and len({t for t, _ in seen}) == 2

        class Broken(torch.nn.Module):
            def infer(self, x, edge_index, edge_attr):
                raise RuntimeError("broken piece")

        with pytest.raises(RuntimeError, match="broken piece"):
            concat_logits(Broken(), many, "cpu", batch_size=2)
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(1)
    for a, b in zip(one, two, strict=True):
        np.testing.assert_array_equal(a, b)

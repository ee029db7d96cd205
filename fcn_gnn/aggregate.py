"""GENConv's softmax aggregation for inference: the message ``m = relu(h[src] + e) + eps`` of
every edge, aggregated at its destination as ``sum_k m_k softmax_k(t m_k)`` over the node's
incoming edges (PyG's ``SoftmaxAggregation`` with one learnable temperature ``t``; nodes
without edges get 0).

Two implementations of the same function, used by :meth:`fcn_gnn.model.DeepGCN.infer`:

* :func:`softmax_aggregate` (torch, any device): in place on one (E, C) message tensor.
* :func:`softmax_aggregate_sorted` (CPU, float32, edges sorted by destination): one numba
  loop over the nodes (:func:`_softmax_rows`) that recomputes each message where it needs it
  instead of materialising (E, C) temporaries; its sums run in float64.  On a CPU it costs
  about an eighth of the torch version's CPU time at N = 400 x 8 graphs, C = 32
  (docs/benchmarks/inference.md).

Both are inference only (no autograd).
"""

from __future__ import annotations

import numpy as np
import torch
from numba import njit

__all__ = ["dst_indptr", "softmax_aggregate", "softmax_aggregate_sorted", "sorted_fast_path"]


def softmax_aggregate(h, src, dst, e, t, eps):
    """The aggregation with torch operations, in place on one (E, C) message tensor.

    Args:
        h: (N, C) node features; e: (E, C) edge features (ordered like ``src``/``dst``).
        src, dst: (E,) int64 source and destination of each edge, best sorted by ``dst``.
        t: softmax temperature (float or a 1-element tensor); eps: GENConv's message offset.
    Returns:
        (N, C) float tensor.
    """
    n, c = h.shape
    msg = h.index_select(0, src).add_(e).relu_().add_(eps)
    a = msg * t
    idx = dst[:, None].expand(-1, c)
    mx = a.new_zeros(n, c).scatter_reduce_(0, idx, a, "amax", include_self=False)
    a.sub_(mx.index_select(0, dst)).exp_()
    total = a.new_zeros(n, c).index_add_(0, dst, a).add_(1e-16)
    return a.new_zeros(n, c).index_add_(0, dst, msg.mul_(a)).div_(total)


def dst_indptr(dst: torch.Tensor, n: int) -> torch.Tensor:
    """(n + 1,) int64 offsets of each node's incoming edges in ``dst`` sorted ascending: the
    edges of node ``i`` are ``indptr[i]:indptr[i + 1]``."""
    indptr = torch.zeros(n + 1, dtype=torch.int64)
    torch.cumsum(torch.bincount(dst.cpu(), minlength=n), 0, out=indptr[1:])
    return indptr


def sorted_fast_path(h: torch.Tensor, e: torch.Tensor) -> bool:
    """Whether :func:`softmax_aggregate_sorted` applies: float32 CPU tensors."""
    return (h.device.type == "cpu" and e.device.type == "cpu" and h.dtype == torch.float32
            and e.dtype == torch.float32)


def softmax_aggregate_sorted(h, src, indptr, e, t, eps):
    """The aggregation for float32 CPU tensors whose edges are sorted by destination.

    Args:
        h: (N, C) float32 node features; e: (E, C) float32 edge features, edges sorted by
            destination; src: (E,) int64 sources in that order; indptr: (N + 1,) int64 from
            :func:`dst_indptr`; t: temperature (float or 1-element tensor); eps: offset.
    Returns:
        (N, C) float32 tensor, equal to :func:`softmax_aggregate` to float32 round-off.
    """
    out = torch.empty_like(h)
    _softmax_rows(h.contiguous().numpy(), e.contiguous().numpy(), src.numpy(), indptr.numpy(),
                  float(t), float(eps), out.numpy())
    return out


@njit(cache=True)
def _softmax_rows(h, e, src, indptr, t, eps, out):  # pragma: no cover - numba kernel
    n, c = h.shape
    for i in range(n):
        j0, j1 = indptr[i], indptr[i + 1]
        for k in range(c):
            if j0 == j1:
                out[i, k] = 0.0
                continue
            top = -np.inf
            for j in range(j0, j1):
                m = max(h[src[j], k] + e[j, k], 0.0) + eps
                top = max(top, m * t)
            total = 0.0
            weighted = 0.0
            for j in range(j0, j1):
                m = max(h[src[j], k] + e[j, k], 0.0) + eps
                w = np.exp(m * t - top)
                total += w
                weighted += m * w
            out[i, k] = weighted / (total + 1e-16)

"""DeepGCN node classifier (Li et al., "DeeperGCN"), as used by the paper.

Architecture: node and edge encoders to ``hidden`` channels; ``num_layers`` GENConv
convolutions (softmax aggregation with a learnable temperature by default) inside
``DeepGCNLayer`` blocks of type ``res+`` (norm -> act -> dropout -> conv -> residual) with
LayerNorm and ReLU; a final norm/act and a linear head giving one logit per node.

The first layer's convolution is applied without the pre-activation (as in the reference
``res+`` implementation: the residual stream starts with a plain convolution).

Edge encoders (``edge_encoder``):

``"linear"`` (the paper's model)
    one ``nn.Linear`` of the edge features.
``"gap_rbf"``
    :class:`GapRBFEncoder`: computes the surface gap ``h = r - a_src - a_dst`` of every edge
    *inside the model* from the edge's ``r`` (column ``r_index`` of the edge features) and the
    two endpoints' radii (column ``radius_index`` of the node features), in float64, maps it to
    ``u = asinh(h / gap_scale)`` (``gap_transform="asinh"``, linear within ``gap_scale`` of
    contact, logarithmic beyond) or ``u = h / gap_scale`` (``"linear"``), expands ``u`` in
    ``num_rbf`` Gaussian radial basis functions on ``[rbf_min, rbf_max]`` and feeds
    ``[u, rbf(u), a_src + a_dst, |a_src - a_dst|, edge features]`` to an MLP of
    ``edge_mlp_layers`` layers (``edge_hidden`` channels).  It uses no input beyond the paper's:
    the gap is a function of ``r`` and the radii.

Why ``gap_rbf`` (docs/training.md, "Why the paper's inputs give 0.80"): under the Critical Load
Model the label is a threshold of about 1e-4 a on the overlap, i.e. on ``r - a_i - a_j``; raw
``r`` varies by O(1) over the edges, so a linear encoder needs weights of order 1e4 to resolve
it, which Adam at lr 5e-3 does not reach in a training run.  Float32 resolution is not the limit
(eps(2.5) = 2.4e-7 a).

Optional input standardisation: :meth:`DeepGCN.fit_scaler` stores the per-feature mean and
standard deviation of the training graphs as buffers, so a checkpoint carries them (the gap of
``gap_rbf`` is always computed from the raw inputs).
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch_geometric.nn import DeepGCNLayer, GENConv
from torch_geometric.nn.aggr import SoftmaxAggregation

from fcn_common.values import as_int, as_real

__all__ = ["DeepGCN", "GapRBFEncoder", "softmax_aggregate", "AGGREGATIONS", "EDGE_ENCODERS", "GAP_TRANSFORMS"]

#: aggregations accepted by :class:`DeepGCN` (those of GENConv)
AGGREGATIONS = ("softmax", "powermean", "mean", "max", "add", "sum")
#: edge encoders accepted by :class:`DeepGCN`
EDGE_ENCODERS = ("linear", "gap_rbf")
#: maps of the surface gap accepted by :class:`GapRBFEncoder`
GAP_TRANSFORMS = ("asinh", "linear")


def _check_int(owner, name, v, lo) -> int:
    """``v`` as a Python int (numpy integers included) if it is an integer >= ``lo``."""
    n = as_int(v)
    if n is None or n < lo:
        raise ValueError(f"{owner} {name}={v!r} is invalid: must be an integer >= {lo}")
    return n


def _check_real(owner, name, v) -> float:
    """``v`` as a Python float (numpy scalars included) if it is a finite number."""
    x = as_real(v)
    if x is None or not math.isfinite(x):
        raise ValueError(f"{owner} {name}={v!r} is invalid: must be a finite number")
    return x


def _check_pos(owner, name, v) -> float:
    x = as_real(v)
    if x is None or not math.isfinite(x) or x <= 0:
        raise ValueError(f"{owner} {name}={v!r} is invalid: must be a finite number > 0")
    return x


class GapRBFEncoder(nn.Module):
    """Edge encoder on the surface gap computed from the edge's ``r`` and the endpoint radii.

    Args:
        edge_dim: number of edge input features.
        node_dim: number of node input features.
        out_dim: output channels (the DeepGCN's ``hidden``).
        gap_scale: length (units of the small radius) the gap is divided by; choose it near the
            label's overlap threshold (F0 / (kn abar) = 1e-4 at sigma/sigma0 = 10).
        gap_transform: ``"asinh"`` (``u = asinh(h / gap_scale)``) or ``"linear"`` (``h / gap_scale``).
        num_rbf: Gaussian basis functions of ``u`` (0: ``u`` alone).
        rbf_min, rbf_max: centres of the first and last basis function (in ``u``).
        rbf_width: their standard deviation (``None``: the centre spacing).
        edge_hidden: channels of the MLP's hidden layers (``None``: ``out_dim``).
        edge_mlp_layers: layers of the MLP (1: a linear map).
        raw_features: also feed the edge features themselves (standardised if the model is).
        r_index: column of the centre distance ``r`` in the edge features.
        radius_index: column of the radius in the node features.
    """

    def __init__(self, edge_dim: int, node_dim: int, out_dim: int, *, gap_scale: float = 1e-4,
                 gap_transform: str = "asinh", num_rbf: int = 32, rbf_min: float = -8.0,
                 rbf_max: float = 10.0, rbf_width: float | None = None,
                 edge_hidden: int | None = None, edge_mlp_layers: int = 2,
                 raw_features: bool = True, r_index: int = 0, radius_index: int = 0):
        super().__init__()
        owner = "DeepGCN(edge_encoder='gap_rbf')"
        gap_scale = _check_pos(owner, "gap_scale", gap_scale)
        if gap_transform not in GAP_TRANSFORMS:
            raise ValueError(f"{owner} gap_transform={gap_transform!r} is invalid: "
                             f"allowed {list(GAP_TRANSFORMS)}")
        edge_dim, node_dim = _check_int(owner, "edge_dim", edge_dim, 1), \
            _check_int(owner, "node_dim", node_dim, 1)
        out_dim = _check_int(owner, "out_dim", out_dim, 1)
        num_rbf = _check_int(owner, "num_rbf", num_rbf, 0)
        edge_mlp_layers = _check_int(owner, "edge_mlp_layers", edge_mlp_layers, 1)
        if edge_hidden is not None:
            edge_hidden = _check_int(owner, "edge_hidden", edge_hidden, 1)
        rbf_min, rbf_max = _check_real(owner, "rbf_min", rbf_min), \
            _check_real(owner, "rbf_max", rbf_max)
        if not rbf_min < rbf_max:
            raise ValueError(f"{owner} rbf_min={rbf_min!r}, rbf_max={rbf_max!r} are invalid: "
                             "must be finite with rbf_min < rbf_max")
        if rbf_width is not None:
            rbf_width = _check_pos(owner, "rbf_width", rbf_width)
        ri, rad = as_int(r_index), as_int(radius_index)
        if ri is None or not 0 <= ri < edge_dim:
            raise ValueError(f"{owner} r_index={r_index!r} is invalid: must be an edge feature "
                             f"column in [0, {edge_dim})")
        if rad is None or not 0 <= rad < node_dim:
            raise ValueError(f"{owner} radius_index={radius_index!r} is invalid: must be a "
                             f"node feature column in [0, {node_dim})")
        self.gap_scale = gap_scale
        self.gap_transform = gap_transform
        self.raw_features = bool(raw_features)
        self.r_index, self.radius_index = ri, rad
        #: the checked arguments as plain Python values (a model's saved hyperparameters)
        self.config = dict(gap_scale=gap_scale, gap_transform=gap_transform, num_rbf=num_rbf,
                           rbf_min=rbf_min, rbf_max=rbf_max, rbf_width=rbf_width,
                           edge_hidden=edge_hidden, edge_mlp_layers=edge_mlp_layers,
                           r_index=ri, radius_index=rad)
        centres = torch.linspace(rbf_min, rbf_max, num_rbf) if num_rbf else \
            torch.zeros(0)
        spacing = (rbf_max - rbf_min) / max(num_rbf - 1, 1)
        self.register_buffer("centres", centres, persistent=False)
        self.inv_width = 1.0 / float(rbf_width if rbf_width is not None else spacing)
        in_dim = 1 + num_rbf + 2 + (edge_dim if self.raw_features else 0)
        width = out_dim if edge_hidden is None else edge_hidden
        dims = [in_dim] + [width] * (edge_mlp_layers - 1) + [out_dim]
        layers: list[nn.Module] = []
        for k in range(edge_mlp_layers):
            layers.append(nn.Linear(dims[k], dims[k + 1]))
            if k < edge_mlp_layers - 1:
                layers.append(nn.ReLU())
        self.mlp = nn.Sequential(*layers)

    def reset_parameters(self) -> None:
        for m in self.mlp:
            if isinstance(m, nn.Linear):
                m.reset_parameters()

    def gap(self, x_raw, edge_index, edge_attr_raw):
        """``(h, a_src, a_dst)`` in float64: surface gap of every edge and its radii."""
        a = x_raw[:, self.radius_index].double()
        a_src, a_dst = a[edge_index[0]], a[edge_index[1]]
        h = edge_attr_raw[:, self.r_index].double() - a_src - a_dst
        return h, a_src, a_dst

    def forward(self, x_raw, edge_index, edge_attr_raw, edge_attr=None):
        h, a_src, a_dst = self.gap(x_raw, edge_index, edge_attr_raw)
        u = h / self.gap_scale
        if self.gap_transform == "asinh":
            u = torch.asinh(u)
        u = u.to(edge_attr_raw.dtype)[:, None]
        cols = [u]
        if self.centres.numel():
            # exp of an argument clamped at -50 (e^-50 ~ 2e-22, i.e. 0 to the MLP): arguments
            # that underflow to subnormal floats make exp ~10x slower on x86 CPUs
            if torch.is_grad_enabled():
                q = (0.5 * ((u - self.centres) * self.inv_width).square()).clamp_max_(50.0)
                cols.append(torch.exp(q.neg_()))
            else:  # the same operations in place: one (E, num_rbf) tensor instead of five
                q = (u - self.centres).mul_(self.inv_width).square_().mul_(0.5)
                cols.append(q.clamp_max_(50.0).neg_().exp_())
        cols.append(torch.stack([a_src + a_dst, (a_src - a_dst).abs()], 1).to(u.dtype))
        if self.raw_features:
            cols.append(edge_attr_raw if edge_attr is None else edge_attr)
        return self.mlp(torch.cat(cols, 1))


class DeepGCN(nn.Module):
    """DeepGCN with GENConv in ``res+`` blocks; one logit per node.

    Args:
        node_dim: number of node input features.
        edge_dim: number of edge input features.
        hidden: hidden channels (paper: 64).
        num_layers: number of GENConv layers (paper: 2).
        dropout: dropout probability inside the blocks and before the head.
        aggr: GENConv aggregation, one of :data:`AGGREGATIONS`.
        t: initial softmax temperature.
        learn_t: learn the softmax temperature (only meaningful for ``aggr="softmax"``).
        p: initial power of ``powermean``; ``learn_p`` learns it.
        mlp_layers: number of layers of GENConv's internal MLP.
        conv_bias: bias of GENConv's output (PyG's default is ``False``).
        standardize: apply the fitted input scaler (see :meth:`fit_scaler`).
        out_dim: logits per node (1 for binary classification).
        edge_encoder: ``"linear"`` (the paper's) or ``"gap_rbf"`` (:class:`GapRBFEncoder`).
        gap_scale, gap_transform, num_rbf, rbf_min, rbf_max, rbf_width, edge_hidden,
        edge_mlp_layers, raw_edge_features, r_index, radius_index: the ``gap_rbf`` encoder's
            arguments (see :class:`GapRBFEncoder`; ``raw_edge_features`` is its
            ``raw_features``); ignored by ``"linear"``.
    """

    def __init__(
        self,
        node_dim: int,
        edge_dim: int,
        hidden: int = 64,
        num_layers: int = 2,
        dropout: float = 0.1,
        aggr: str = "softmax",
        t: float = 1.0,
        learn_t: bool = True,
        p: float = 1.0,
        learn_p: bool = False,
        mlp_layers: int = 2,
        conv_bias: bool = False,
        standardize: bool = False,
        out_dim: int = 1,
        edge_encoder: str = "linear",
        gap_scale: float = 1e-4,
        gap_transform: str = "asinh",
        num_rbf: int = 32,
        rbf_min: float = -8.0,
        rbf_max: float = 10.0,
        rbf_width: float | None = None,
        edge_hidden: int | None = None,
        edge_mlp_layers: int = 2,
        raw_edge_features: bool = True,
        r_index: int = 0,
        radius_index: int = 0,
    ):
        super().__init__()
        node_dim, edge_dim, hidden, num_layers, mlp_layers, out_dim = (
            _check_int("DeepGCN", name, v, lo) for name, v, lo in (
                ("node_dim", node_dim, 1), ("edge_dim", edge_dim, 1), ("hidden", hidden, 1),
                ("num_layers", num_layers, 1), ("mlp_layers", mlp_layers, 1),
                ("out_dim", out_dim, 1)))
        dropout, t, p = (_check_real("DeepGCN", name, v)
                         for name, v in (("dropout", dropout), ("t", t), ("p", p)))
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"DeepGCN dropout={dropout!r} is invalid: must lie in [0, 1)")
        learn_t, learn_p, conv_bias, standardize = (bool(b) for b in (learn_t, learn_p,
                                                                       conv_bias, standardize))
        if aggr not in AGGREGATIONS:
            raise ValueError(f"DeepGCN aggr={aggr!r} is invalid: allowed {list(AGGREGATIONS)}")
        if edge_encoder not in EDGE_ENCODERS:
            raise ValueError(f"DeepGCN edge_encoder={edge_encoder!r} is invalid: "
                             f"allowed {list(EDGE_ENCODERS)}")
        self.hparams = dict(node_dim=node_dim, edge_dim=edge_dim, hidden=hidden,
                            num_layers=num_layers, dropout=float(dropout), aggr=aggr, t=t,
                            learn_t=learn_t, p=p, learn_p=learn_p, mlp_layers=mlp_layers,
                            conv_bias=conv_bias, standardize=standardize, out_dim=out_dim,
                            edge_encoder=edge_encoder)
        self.dropout = float(dropout)
        self.standardize = bool(standardize)
        self.edge_encoder_kind = edge_encoder
        self.node_encoder = nn.Linear(node_dim, hidden)
        if edge_encoder == "linear":
            self.edge_encoder = nn.Linear(edge_dim, hidden)
        else:
            gap_kw = dict(gap_scale=gap_scale, gap_transform=gap_transform, num_rbf=num_rbf,
                          rbf_min=rbf_min, rbf_max=rbf_max, rbf_width=rbf_width,
                          edge_hidden=edge_hidden, edge_mlp_layers=edge_mlp_layers,
                          r_index=r_index, radius_index=radius_index)
            self.edge_encoder = GapRBFEncoder(edge_dim, node_dim, hidden,
                                              raw_features=raw_edge_features, **gap_kw)
            self.hparams.update(self.edge_encoder.config,
                                raw_edge_features=bool(raw_edge_features))
        self.node_dim, self.edge_dim = node_dim, edge_dim
        self.layers = nn.ModuleList()
        for _ in range(num_layers):
            conv = GENConv(
                hidden, hidden, aggr=aggr, t=t, learn_t=learn_t and aggr == "softmax",
                p=p, learn_p=learn_p and aggr == "powermean", num_layers=mlp_layers,
                norm="layer", bias=conv_bias,
            )
            norm = nn.LayerNorm(hidden, elementwise_affine=True)
            act = nn.ReLU(inplace=False)
            self.layers.append(DeepGCNLayer(conv, norm, act, block="res+", dropout=self.dropout))
        self.head = nn.Linear(hidden, out_dim)
        self.register_buffer("node_mean", torch.zeros(node_dim))
        self.register_buffer("node_std", torch.ones(node_dim))
        self.register_buffer("edge_mean", torch.zeros(edge_dim))
        self.register_buffer("edge_std", torch.ones(edge_dim))

    # ------------------------------------------------------------------ scaler
    @torch.no_grad()
    def fit_scaler(self, graphs) -> None:
        """Fit the input standardisation on an iterable of ``Data`` (the training graphs)."""
        xs = [g.x for g in graphs]
        es = [g.edge_attr for g in graphs if g.edge_attr.shape[0] > 0]
        if not xs or not es:
            raise ValueError("fit_scaler needs at least one graph with edges")
        x = torch.cat(xs).double()
        e = torch.cat(es).double()
        self.node_mean.copy_(x.mean(0))
        self.node_std.copy_(x.std(0, unbiased=False).clamp_min(1e-12))
        self.edge_mean.copy_(e.mean(0))
        self.edge_std.copy_(e.std(0, unbiased=False).clamp_min(1e-12))
        # a constant feature (e.g. a monodisperse radius) would be divided by ~0: leave it unscaled
        self.node_std[x.std(0) < 1e-12] = 1.0
        self.edge_std[e.std(0) < 1e-12] = 1.0

    def reset_parameters(self) -> None:
        self.node_encoder.reset_parameters()
        self.edge_encoder.reset_parameters()
        for layer in self.layers:
            layer.reset_parameters()
        self.head.reset_parameters()

    # ------------------------------------------------------------------ forward
    def _encode(self, x, edge_index, edge_attr):
        """``(h, e)``: the encoded (standardised if fitted) node and edge features."""
        x_raw, e_raw = x, edge_attr
        if self.standardize:
            x = (x - self.node_mean) / self.node_std
            edge_attr = (edge_attr - self.edge_mean) / self.edge_std
        h = self.node_encoder(x)
        if self.edge_encoder_kind == "linear":
            e = self.edge_encoder(edge_attr)
        else:
            e = self.edge_encoder(x_raw, edge_index, e_raw, edge_attr)
        return h, e

    def forward(self, x, edge_index, edge_attr):
        if x.shape[1] != self.node_dim:
            raise ValueError(f"DeepGCN expects {self.node_dim} node features, got {x.shape[1]}")
        if edge_attr.shape[1] != self.edge_dim:
            raise ValueError(f"DeepGCN expects {self.edge_dim} edge features, "
                             f"got {edge_attr.shape[1]}")
        h, e = self._encode(x, edge_index, edge_attr)
        h = self.layers[0].conv(h, edge_index, e)
        for layer in self.layers[1:]:
            h = layer(h, edge_index, e)
        first = self.layers[0]
        h = first.act(first.norm(h))
        h = nn.functional.dropout(h, p=self.dropout, training=self.training)
        out = self.head(h)
        return out.squeeze(-1) if out.shape[-1] == 1 else out

    # ------------------------------------------------------------------ inference
    @torch.inference_mode()
    def infer(self, x, edge_index, edge_attr):
        """Logits of :meth:`forward` in eval mode, computed for inference (no autograd).

        The same function as ``forward`` up to float32 round-off (the softmax's division is
        done per node after the sum instead of per edge; the labels ``logit > 0`` agree):
        the edges are sorted by destination once (stable, so each node's terms are summed in
        the same order), and the ``softmax`` aggregation of GENConv runs as in-place
        operations on one message tensor of the edges (:func:`softmax_aggregate`) instead of
        PyG's chain of fresh (E, hidden) tensors and gathers.  Fewer and smaller temporaries
        matter on a CPU: each large fresh tensor is new memory from the OS (page faults)
        and a pass through memory.  Other aggregations use GENConv itself.  Raises like
        ``forward`` on wrong feature counts; the model must be in eval mode.
        """
        if self.training:
            raise RuntimeError("DeepGCN.infer needs eval mode (model.eval()): it has no dropout")
        if x.shape[1] != self.node_dim or edge_attr.shape[1] != self.edge_dim:
            return self(x, edge_index, edge_attr)  # forward names the wrong dimension
        perm = torch.argsort(edge_index[1], stable=True)
        edge_index, edge_attr = edge_index[:, perm], edge_attr[perm]
        h, e = self._encode(x, edge_index, edge_attr)
        src, dst = edge_index[0].contiguous(), edge_index[1].contiguous()
        h = _conv(self.layers[0].conv, h, edge_index, src, dst, e)
        for layer in self.layers[1:]:
            h = h + _conv(layer.conv, layer.act(layer.norm(h)), edge_index, src, dst, e)
        first = self.layers[0]
        out = self.head(first.act(first.norm(h)))
        return out.squeeze(-1) if out.shape[-1] == 1 else out


#: GENConv submodules that :func:`softmax_aggregate`'s caller (``_conv``) does not replicate
_GENCONV_EXTRAS = ("lin_src", "lin_edge", "lin_aggr_out", "msg_norm", "lin_dst")


def _conv(conv, h, edge_index, src, dst, e):
    """``conv(h, edge_index, e)`` of a GENConv in eval mode, with :func:`softmax_aggregate`
    where its aggregation is a softmax and it has no input/output projections."""
    agg = conv.aggr_module
    if (not isinstance(agg, SoftmaxAggregation) or agg.channels != 1
            or any(hasattr(conv, k) for k in _GENCONV_EXTRAS)):
        return conv(h, edge_index, e)
    out = softmax_aggregate(h, src, dst, e, agg.t, conv.eps)
    return conv.mlp(out.add_(h))


def softmax_aggregate(h, src, dst, e, t, eps):
    """GENConv's message ``m = relu(h[src] + e) + eps`` aggregated at ``dst`` with PyG's
    ``SoftmaxAggregation``: ``sum_k m_k softmax_k(t m_k)`` over each node's incoming edges
    (nodes without edges get 0), in place on one (E, C) message tensor.

    Args:
        h: (N, C) node features; e: (E, C) edge features (ordered like ``src``/``dst``).
        src, dst: (E,) int64 source and destination of each edge, best sorted by ``dst``.
        t: softmax temperature (float or a 1-element tensor); eps: GENConv's message offset.
    Returns:
        (N, C) float tensor.  Inference only (in-place operations, no autograd).
    """
    n, c = h.shape
    msg = h.index_select(0, src).add_(e).relu_().add_(eps)
    a = msg * t
    idx = dst[:, None].expand(-1, c)
    mx = a.new_zeros(n, c).scatter_reduce_(0, idx, a, "amax", include_self=False)
    a.sub_(mx.index_select(0, dst)).exp_()
    total = a.new_zeros(n, c).index_add_(0, dst, a).add_(1e-16)
    return a.new_zeros(n, c).index_add_(0, dst, msg.mul_(a)).div_(total)

"""DeepGCN node classifier (Li et al., "DeeperGCN"), as used by the paper.

Architecture: linear node and edge encoders to ``hidden`` channels; ``num_layers``
GENConv convolutions (softmax aggregation with a learnable temperature by default) inside
``DeepGCNLayer`` blocks of type ``res+`` (norm -> act -> dropout -> conv -> residual) with
LayerNorm and ReLU; a final norm/act and a linear head giving one logit per node.

The first layer's convolution is applied without the pre-activation (as in the reference
``res+`` implementation: the residual stream starts with a plain convolution).

Optional input standardisation: :meth:`DeepGCN.fit_scaler` stores the per-feature mean and
standard deviation of the training graphs as buffers, so a checkpoint carries them.
"""

from __future__ import annotations

import torch
from torch import nn
from torch_geometric.nn import DeepGCNLayer, GENConv

__all__ = ["DeepGCN", "AGGREGATIONS"]

#: aggregations accepted by :class:`DeepGCN` (those of GENConv)
AGGREGATIONS = ("softmax", "powermean", "mean", "max", "add", "sum")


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
    ):
        super().__init__()
        for name, v, lo in (("node_dim", node_dim, 1), ("edge_dim", edge_dim, 1),
                            ("hidden", hidden, 1), ("num_layers", num_layers, 1),
                            ("mlp_layers", mlp_layers, 1), ("out_dim", out_dim, 1)):
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ValueError(f"DeepGCN {name}={v!r} is invalid: must be an integer >= {lo}")
        if not 0.0 <= float(dropout) < 1.0:
            raise ValueError(f"DeepGCN dropout={dropout!r} is invalid: must lie in [0, 1)")
        if aggr not in AGGREGATIONS:
            raise ValueError(f"DeepGCN aggr={aggr!r} is invalid: allowed {list(AGGREGATIONS)}")
        self.hparams = dict(node_dim=node_dim, edge_dim=edge_dim, hidden=hidden,
                            num_layers=num_layers, dropout=float(dropout), aggr=aggr, t=t,
                            learn_t=learn_t, p=p, learn_p=learn_p, mlp_layers=mlp_layers,
                            conv_bias=conv_bias, standardize=standardize, out_dim=out_dim)
        self.dropout = float(dropout)
        self.standardize = bool(standardize)
        self.node_encoder = nn.Linear(node_dim, hidden)
        self.edge_encoder = nn.Linear(edge_dim, hidden)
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
    def forward(self, x, edge_index, edge_attr):
        if x.shape[1] != self.node_encoder.in_features:
            raise ValueError(f"DeepGCN expects {self.node_encoder.in_features} node features, "
                             f"got {x.shape[1]}")
        if edge_attr.shape[1] != self.edge_encoder.in_features:
            raise ValueError(f"DeepGCN expects {self.edge_encoder.in_features} edge features, "
                             f"got {edge_attr.shape[1]}")
        if self.standardize:
            x = (x - self.node_mean) / self.node_std
            edge_attr = (edge_attr - self.edge_mean) / self.edge_std
        h = self.node_encoder(x)
        e = self.edge_encoder(edge_attr)
        h = self.layers[0].conv(h, edge_index, e)
        for layer in self.layers[1:]:
            h = layer(h, edge_index, e)
        first = self.layers[0]
        h = first.act(first.norm(h))
        h = nn.functional.dropout(h, p=self.dropout, training=self.training)
        out = self.head(h)
        return out.squeeze(-1) if out.shape[-1] == 1 else out

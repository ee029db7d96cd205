# DeepGCN for the paper's inputs (node [a]; edges [r, dx, dy, sin, cos]): the edge encoder
# computes the surface gap h = r - a_i - a_j of every edge inside the model (float64, from the
# edge's r and the endpoint radii), maps it to u = asinh(h / gap_scale), expands u in Gaussian
# radial basis functions and encodes [u, rbf(u), a_i + a_j, |a_i - a_j|, edge features] with an
# MLP.  Why and what each piece buys: docs/training.md ("Why the paper's inputs give 0.80").
#   python -m fcn_gnn.train +exp=... +inputs=paper model=deepgcn_gap
defaults:
  - deepgcn
  - _self_

edge_encoder: gap_rbf
# 32 channels: as accurate as the paper's 64 here and ~5x cheaper to train to early stop
# (docs/benchmarks/training.md); model.hidden=64 gives the paper's width
hidden: 32
standardize: false    # the gap uses raw r and a anyway; +inputs=paper sets false too
gap_scale: 1.0e-4     # ~ the CLM overlap threshold F0 / (kn abar) at sigma/sigma0 = 10
gap_transform: asinh  # asinh | linear
num_rbf: 32
rbf_min: -8.0         # in u = asinh(h / gap_scale): overlaps up to ~0.15 a
rbf_max: 10.0         # gaps up to ~2 a
rbf_width: null       # null = centre spacing
edge_hidden: null     # null = hidden
edge_mlp_layers: 2
raw_edge_features: true
r_index: 0            # column of r in the edge features ("paper": r first)
radius_index: 0       # column of the radius in the node features

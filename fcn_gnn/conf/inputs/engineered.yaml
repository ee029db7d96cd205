# @package _global_
# The project's engineered inputs (input set "engineered" of `python -m fcn_gnn.study`): the
# paper's edge features plus the overlap max(a_i + a_j - r_ij, 0) / 1e-3 a computed from the
# float64 positions, inputs standardised (as every conf/exp/ study config).
data:
  node_features: radius
  edge_features: paper
  extra_edge_features: [overlap]
model:
  standardize: true

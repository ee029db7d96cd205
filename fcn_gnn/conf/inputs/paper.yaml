# @package _global_
# The paper's inputs (used by `python -m fcn_gnn.study` as input set "paper"): node radius;
# edges [r, dx, dy, sin theta, cos theta] as the graph builder gives them, nothing else.
# Anything the model computes from these inside itself is fair (conf/model/).
data:
  node_features: radius
  edge_features: paper
  extra_edge_features: []
model:
  standardize: false

# DeepGCN (GENConv in res+ blocks) as in the paper: linear node and edge encoders.
# node_dim/edge_dim are filled in from the data.  For the paper's inputs use
# `model=deepgcn_gap` (the surface gap computed inside the model; docs/training.md).
_target_: fcn_gnn.model.DeepGCN
hidden: 64
num_layers: 2
dropout: 0.1
aggr: softmax         # softmax | powermean | mean | max | add
t: 1.0
learn_t: true
p: 1.0
learn_p: false
mlp_layers: 2
conv_bias: false
# standardise node/edge inputs with the training set's mean and std (stored in the model)
standardize: false
# "linear" (the paper's) | "gap_rbf" (see conf/model/deepgcn_gap.yaml)
edge_encoder: linear

# DeepGCN (GENConv in res+ blocks); node_dim/edge_dim are filled in from the data.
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

# Data of one training condition and its test conditions, sampled by fcn_gnn.sample into
# the HDF5 cache (keyed by config hash; sweeps reuse it).  Paper scale: N = 400,
# 400 graphs per condition (320 train / 80 validation).
cache_dir: ${oc.env:FCN_CACHE,data/cache}   # shared with `python -m fcn_gnn.sample`
# fcn_env.graph feature sets: node "radius" | "radius+coordination";
# edge "paper" ([r, dx, dy, sin, cos]) | "paper+gap" (adds surface gap h) | "paper+xi"
node_features: radius
edge_features: paper
# extra edge features computed from float64 positions: [] or [overlap] (max(overlap,0)/overlap_scale)
extra_edge_features: []
overlap_scale: 1.0e-3
# edges: pairs with reduced gap xi < max_gap (the lubrication range)
max_gap: 0.5
val_fraction: 0.2
# "run": frames of one seed stay on one side of the split; "frame": split frames
split_by: run
split_seed: ${seed}
# seed of the positional-noise draws (noise is reproducible per run seed and frame)
noise_seed: ${seed}
# test conditions without explicit seeds use the training seeds + this offset
test_seed_offset: 1000
# a cached run file that fails its checks: raise (stop, naming the file) | regenerate (move it
# aside to *.corrupt and sample it again)
on_corrupt: raise

# SimConfig fields shared by every condition (a condition's `sim` overrides them)
sim:
  n_particles: 400
  phi: 0.70
  size_ratio: 1.4
  stress: 10.0
  mu_s: 0.5
  mu_r: 0.0
  critical_load: 1.0

# how conditions are sampled (a condition may override any of these)
sampling:
  mode: steady            # steady | transient
  n_frames: 20            # frames per seed
  seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19]
  mode_kwargs:
    warmup_strain: 1.0
    frame_interval: 0.05
  noise_sigma: 0.0        # Gaussian positional noise (units of a); a list cycles per graph

train:
  name: train
  param: phi
  value: 0.70
  sim: {}

tests:
  - {name: phi0.80, param: phi, value: 0.80, sim: {phi: 0.80}}

# @package _global_
# Quickstart: a reduced-scale version of the paper's phi study that runs on a fresh 2-core
# laptop in a few minutes, sampling included:
#   python -m fcn_gnn.train +exp=quickstart
# N = 200 disks (paper: 400), 10 seeds x 16 frames = 160 graphs (128 train / 32 validation;
# paper: 320 / 80), trained at phi = 0.70, sigma/sigma0 = 10 (CLM, mu_s = 0.5) and tested at
# phi = 0.76 (4 other seeds x 8 frames).  About 2-3 minutes on 2 cores (sampling ~1.5 min).
# Features: the paper's edge features plus the surface gap (paper+gap) and the overlap in
# units of 1e-3 a (extra_edge_features: [overlap]), inputs standardised.  With the paper's raw
# r_ij alone the ~1e-3 a overlaps that decide the labels are hard to resolve; compare with
#   python -m fcn_gnn.train +exp=quickstart data.edge_features=paper \
#       data.extra_edge_features=[] model.standardize=false
exp_name: quickstart

data:
  edge_features: paper+gap
  extra_edge_features: [overlap]
  sim:
    n_particles: 200
    phi: 0.70
    stress: 10.0
  sampling:
    mode: steady
    n_frames: 16
    seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
    mode_kwargs: {warmup_strain: 0.5, frame_interval: 0.05}
  train: {name: train, param: phi, value: 0.70, sim: {}}
  tests:
    - {name: phi0.76, param: phi, value: 0.76, sim: {phi: 0.76}, n_frames: 8, seeds: [1000, 1001, 1002, 1003]}

model:
  standardize: true

trainer:
  max_epochs: 100     # with early stopping (patience 15): bounded without a wall-clock cap
  # no trainer.max_time_s: a wall-clock cap stops at another epoch on a slower or busier
  # machine, so the figures would depend on the load (the same data and seed give the same
  # metrics on every machine with this thread count; a busy one only takes longer)
  max_time_s: null
  num_threads: 1      # small graphs: one thread is as fast, and robust on a busy machine

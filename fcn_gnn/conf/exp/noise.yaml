# @package _global_
# Positional noise (microscopy-like inputs): Gaussian noise sigma_x (units of a) is added to
# the positions before the graph is built; labels stay those of the clean simulation.
# Typical overlaps are ~1e-3 a, so sigma_x >= 1e-3 a hides the geometric signal the exact
# rule relies on: this is where a network could earn its keep.
#   python -m fcn_gnn.train +exp=noise
# Training graphs cycle through all noise levels (one model for all of them); each test set
# is the training condition (other seeds) at one sigma_x.  gap_fitted fits its thresholds
# per noise level on the training split.  Reduced scale: N = 200, 160 training graphs.
exp_name: noise

data:
  extra_edge_features: [overlap]
  sim: {n_particles: 200, phi: 0.70, stress: 10.0, mu_s: 0.5, critical_load: 1.0}
  sampling:
    mode: steady
    n_frames: 16
    seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
    mode_kwargs: {warmup_strain: 0.5, frame_interval: 0.05}
    noise_sigma: [0.0, 1.0e-4, 1.0e-3, 1.0e-2]
  train: {name: train, param: null, value: null, sim: {}}
  tests:
    - {name: sigma0, param: noise_sigma, value: 0.0, noise_sigma: 0.0, n_frames: 8, seeds: [1000, 1001, 1002]}
    - {name: sigma1e-4, param: noise_sigma, value: 1.0e-4, noise_sigma: 1.0e-4, n_frames: 8, seeds: [1000, 1001, 1002]}
    - {name: sigma1e-3, param: noise_sigma, value: 1.0e-3, noise_sigma: 1.0e-3, n_frames: 8, seeds: [1000, 1001, 1002]}
    - {name: sigma1e-2, param: noise_sigma, value: 1.0e-2, noise_sigma: 1.0e-2, n_frames: 8, seeds: [1000, 1001, 1002]}

model:
  standardize: true

trainer:
  max_epochs: 100

# @package _global_
# The paper's rolling-friction study at reduced scale: F0 = 0, phi = 0.70, mu_s = 0.5; train at
# mu_r = 0, test at mu_r = 0.01 ... 0.5:
#   python -m fcn_gnn.train +exp=rolling_friction
# Reduced scale: N = 200, 10 seeds x 16 frames.
exp_name: rolling_friction

data:
  extra_edge_features: [overlap]
  sim: {n_particles: 200, phi: 0.70, stress: 10.0, mu_s: 0.5, mu_r: 0.0, critical_load: 0.0}
  sampling:
    mode: steady
    n_frames: 16
    seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
    mode_kwargs: {warmup_strain: 0.5, frame_interval: 0.05}
  train: {name: train, param: mu_r, value: 0.0, sim: {}}
  tests:
    - {name: mu_r0.01, param: mu_r, value: 0.01, sim: {mu_r: 0.01}, n_frames: 8, seeds: [1000, 1001, 1002]}
    - {name: mu_r0.1, param: mu_r, value: 0.1, sim: {mu_r: 0.1}, n_frames: 8, seeds: [1000, 1001, 1002]}
    - {name: mu_r0.5, param: mu_r, value: 0.5, sim: {mu_r: 0.5}, n_frames: 8, seeds: [1000, 1001, 1002]}

model:
  standardize: true

trainer:
  max_epochs: 100

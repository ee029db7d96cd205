# @package _global_
# The paper's sliding-friction study at reduced scale: F0 = 0 (rate-independent), train at
# mu_s = 0.01, test at mu_s = 0.1 ... 10, at phi = data.sim.phi (paper: 0.70, 0.76, 0.80):
#   python -m fcn_gnn.train -m +exp=sliding_friction data.sim.phi=0.70,0.76
# Reduced scale: N = 200, 10 seeds x 16 frames.
exp_name: sliding_friction

data:
  extra_edge_features: [overlap]
  sim: {n_particles: 200, phi: 0.76, stress: 10.0, mu_s: 0.01, mu_r: 0.0, critical_load: 0.0}
  sampling:
    mode: steady
    n_frames: 16
    seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
    mode_kwargs: {warmup_strain: 0.5, frame_interval: 0.05}
  train: {name: train, param: mu_s, value: 0.01, sim: {}}
  tests:
    - {name: mu_s0.1, param: mu_s, value: 0.1, sim: {mu_s: 0.1}, n_frames: 8, seeds: [1000, 1001, 1002]}
    - {name: mu_s0.5, param: mu_s, value: 0.5, sim: {mu_s: 0.5}, n_frames: 8, seeds: [1000, 1001, 1002]}
    - {name: mu_s1, param: mu_s, value: 1.0, sim: {mu_s: 1.0}, n_frames: 8, seeds: [1000, 1001, 1002]}
    - {name: mu_s10, param: mu_s, value: 10.0, sim: {mu_s: 10.0}, n_frames: 8, seeds: [1000, 1001, 1002]}

model:
  standardize: true

trainer:
  max_epochs: 100

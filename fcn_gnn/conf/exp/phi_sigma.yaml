# @package _global_
# The paper's phi/sigma study at reduced scale: CLM (F0 = 1), mu_s = 0.5, mu_r = 0; train at
# phi = 0.70, test at phi = 0.72 ... 0.80, at the stress data.sim.stress (paper: 5, 10, 50, 100):
#   python -m fcn_gnn.train -m +exp=phi_sigma data.sim.stress=5,10,50,100
# Reduced scale: N = 200, 10 seeds x 16 frames (paper: N = 400, 400 graphs).
exp_name: phi_sigma

data:
  extra_edge_features: [overlap]
  sim: {n_particles: 200, phi: 0.70, stress: 10.0, mu_s: 0.5, mu_r: 0.0, critical_load: 1.0}
  sampling:
    mode: steady
    n_frames: 16
    seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
    mode_kwargs: {warmup_strain: 0.5, frame_interval: 0.05}
  train: {name: train, param: phi, value: 0.70, sim: {}}
  tests:
    - {name: phi0.72, param: phi, value: 0.72, sim: {phi: 0.72}, n_frames: 8, seeds: [1000, 1001, 1002]}
    - {name: phi0.74, param: phi, value: 0.74, sim: {phi: 0.74}, n_frames: 8, seeds: [1000, 1001, 1002]}
    - {name: phi0.76, param: phi, value: 0.76, sim: {phi: 0.76}, n_frames: 8, seeds: [1000, 1001, 1002]}
    - {name: phi0.78, param: phi, value: 0.78, sim: {phi: 0.78}, n_frames: 8, seeds: [1000, 1001, 1002]}
    - {name: phi0.80, param: phi, value: 0.80, sim: {phi: 0.80}, n_frames: 8, seeds: [1000, 1001, 1002]}

model:
  standardize: true

trainer:
  max_epochs: 100

# @package _global_
# A tiny experiment for tests and for checking a launcher (not a physics setting): N = 48
# disks at phi = 0.70, sigma/sigma0 = 10 (CLM, mu_s = 0.5), 4 starts x 3 frames of training
# data (split by start), one test condition at phi = 0.74; a few seconds of sampling and
# training on one core.
#   python -m fcn_gnn.train +exp=smoke
#   python -m fcn_gnn.train -m +exp=smoke hydra/launcher=submitit_local   # the Slurm path, locally
exp_name: smoke

data:
  extra_edge_features: [overlap]
  sim: {n_particles: 48, phi: 0.70, stress: 10.0, mu_s: 0.5, mu_r: 0.0, critical_load: 1.0}
  sampling:
    mode: steady
    n_frames: 3
    seeds: [0, 1, 2, 3]
    mode_kwargs: {warmup_strain: 0.05, frame_interval: 0.01}
  train: {name: train, param: phi, value: 0.70, sim: {}}
  tests:
    - {name: phi0.74, param: phi, value: 0.74, sim: {phi: 0.74}, n_frames: 2, seeds: [1000]}

model:
  hidden: 16
  standardize: true

trainer:
  max_epochs: 5
  num_threads: 1

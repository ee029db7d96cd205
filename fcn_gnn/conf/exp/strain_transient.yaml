# @package _global_
# The paper's strain study at reduced scale: train on independent starts sheared from rest
# to gamma = 0.04 (transient), test on other starts sheared to gamma = 0.1, 0.5, 1 and 2.
# F0 = 0 (rate-independent), phi = 0.76, mu_s = 0.5, mu_r = 0.  With F0 = 0 every contact of
# a frictional suspension is frictional, so the label is "has an overlap".
#   python -m fcn_gnn.train +exp=strain_transient
# Reduced scale: N = 200 (paper 400), 4 runs x 40 starts = 160 training graphs (paper 400),
# 12 starts per test strain.
exp_name: strain_transient

data:
  extra_edge_features: [overlap]
  sim: {n_particles: 200, phi: 0.76, stress: 10.0, mu_s: 0.5, mu_r: 0.0, critical_load: 0.0}
  sampling:
    mode: transient
    n_frames: 40          # independent starts per run
    seeds: [0, 1, 2, 3]
    mode_kwargs: {target_strain: 0.04}
  train: {name: train, param: strain, value: 0.04, sim: {}}
  tests:
    - {name: strain0.1, param: strain, value: 0.1, mode_kwargs: {target_strain: 0.1}, n_frames: 12, seeds: [1000]}
    - {name: strain0.5, param: strain, value: 0.5, mode_kwargs: {target_strain: 0.5}, n_frames: 12, seeds: [1000]}
    - {name: strain1, param: strain, value: 1.0, mode_kwargs: {target_strain: 1.0}, n_frames: 12, seeds: [1000]}
    - {name: strain2, param: strain, value: 2.0, mode_kwargs: {target_strain: 2.0}, n_frames: 12, seeds: [1000]}

model:
  standardize: true

trainer:
  max_epochs: 100

# Paper study "strain" (DESIGN §6): rate-independent (F0 = 0), phi = 0.76, mu_s = 0.5, mu_r = 0.
# Train on the transient at strain 0.04 (many independent starts) and at steady state:
#   python -m fcn_gnn.sample sim=strain mode=transient target_strain=0.04 n_frames=400
#   python -m fcn_gnn.sample sim=strain mode=steady warmup_strain=1.0 n_frames=400
defaults:
  - default
  - _self_
phi: 0.76
mu_s: 0.5
mu_r: 0.0
critical_load: 0.0

# Paper study "rolling friction" (DESIGN §6): rate-independent (F0 = 0), phi = 0.70, mu_s = 0.5;
# train mu_r = 0 (and 0.01), test mu_r = 0 ... 0.5:
#   python -m fcn_gnn.sample -m sim=rolling_friction sim.mu_r=0,0.01,0.05,0.1,0.5
defaults:
  - default
  - _self_
phi: 0.70
mu_s: 0.5
mu_r: 0.0
critical_load: 0.0

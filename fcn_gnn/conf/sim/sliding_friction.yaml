# Paper study "sliding friction" (DESIGN §6): rate-independent (F0 = 0), mu_r = 0,
# phi in {0.70, 0.76, 0.80}; train mu_s = 0.01 (and 10; 0.5 at phi = 0.80), test 0.01 ... 10:
#   python -m fcn_gnn.sample -m sim=sliding_friction sim.phi=0.70,0.76,0.80 sim.mu_s=0.01,0.1,0.5,1,10
defaults:
  - default
  - _self_
phi: 0.76
mu_s: 0.01
mu_r: 0.0
critical_load: 0.0

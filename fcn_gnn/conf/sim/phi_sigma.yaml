# Paper study "phi and sigma" (DESIGN §6): CLM friction, mu_s = 0.5, mu_r = 0.
# Train at phi = 0.70 (and 0.80); test phi = 0.70 ... 0.80, sigma/sigma0 in {5, 10, 50, 100}:
#   python -m fcn_gnn.sample -m sim=phi_sigma sim.phi=0.70,0.72,0.74,0.76,0.78,0.80 sim.stress=5,10,50,100
defaults:
  - default
  - _self_
phi: 0.70
stress: 10.0
mu_s: 0.5
mu_r: 0.0
critical_load: 1.0

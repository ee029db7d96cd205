# A small, fast system for smoke tests and examples (not a physics setting).
defaults:
  - default
  - _self_
n_particles: 24
phi: 0.6
stress: 10.0

# Every SimConfig field with its default (fcn_env/config.py documents units and meaning).
# The other presets in conf/sim/ start from this one; override single fields with sim.FIELD=VALUE.
# tests/test_sampler.py checks that this file matches SimConfig. The packing seed is not here:
# the sampler takes it from the top-level `seeds` (conf/sample.yaml).
n_particles: 400
phi: 0.76
size_ratio: 1.4
control: stress
stress: 10.0
shear_rate: 0.0
mu_s: 0.5
mu_r: 0.0
critical_load: 1.0
contact_law: lfdem
kn: null
kn_per_stress: 1000.0
kt_ratio: 0.5
kr_ratio: 0.5
lub_delta: 0.001
lub_max_gap: 0.5
disp_max: 0.002
spring_dt_fraction: 1.0
springs: auto
rolling_springs: auto
integrator: euler
aspect: 1.0
skin: 0.4
jam_rate: 0.0001
jam_strain: 0.02
jam_confirm_windows: 3
max_overlap_abort: 0.2
solver: auto
refactor_iters: 5
solver_rtol: 1.0e-06
solver_backend: auto

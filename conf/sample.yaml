# python -m fcn_gnn.sample [overrides]   (fcn_gnn/sample.py documents modes, cache and resumption)
# Sweeps: python -m fcn_gnn.sample -m sim.phi=0.70,0.76 seeds=0,1 [hydra/launcher=joblib]
defaults:
  - sim: default          # presets: phi_sigma, sliding_friction, rolling_friction, strain, tiny
  - _self_

mode: steady              # steady | transient | episode (env episode under `protocol`)
n_frames: 400             # frames per run (transient: independent starts per run)
seeds: 0                  # a packing seed or a list of them ([0,1,2]); one file per seed
cache_dir: ${oc.env:FCN_CACHE,data/cache}  # $FCN_CACHE or data/cache (relative: from the launch dir); shared with fcn_gnn.train
warmup_strain: 1.0        # steady, episode: strain before the first frame
frame_interval: 0.05      # steady, episode: strain between frames
target_strain: 0.04       # transient: strain of each start's frame
rheology_interval: 0.01   # strain between rheology records (frame_interval, warmup_strain: multiples); episode: the env's strain_per_step
progress: true            # tqdm progress bars
on_corrupt: raise         # raise | regenerate (a corrupt cached file)
verify: full              # full | header: how cached files are checked before reuse
checkpoint_seconds: 60    # wall time between checkpoints of a run being sampled
protocol:                 # episode: target stress sigma/sigma0 per env step (fcn_gnn/episodes.py)
  kind: constant          # constant | step | ramp | oscillation
  stress: null            # level at the start (null: sim.stress); all in [stress/10, 10 stress]
  stress_after: null      # step: level from step_strain on
  step_strain: null       # step: strain of the step
  stress_end: null        # ramp: level at ramp_end
  ramp_start: null        # ramp: strain where it starts (null: 0)
  ramp_end: null          # ramp: strain where it ends
  amplitude: null         # oscillation: stress + amplitude sin(2 pi strain / period + phase)
  period: null            # oscillation: period in strain
  phase: null             # oscillation: radians (null: 0)

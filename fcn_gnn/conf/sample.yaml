# python -m fcn_gnn.sample [overrides]   (fcn_gnn/sample.py documents modes, cache and resumption)
# Sweeps: python -m fcn_gnn.sample -m sim.phi=0.70,0.76 seeds=0,1 [hydra/launcher=joblib]
# `sample_schema` is the structured config fcn_gnn.sample.SampleConfig: it fixes every key and
# type (a misspelt key fails at composition) and holds the sampling parameters' defaults, which
# are fcn_gnn.sample.SamplingSpec's (set them here or on the command line):
#   warmup_strain      steady, episode: strain before the first frame
#   frame_interval     steady, episode, strains: strain between frames
#   target_strain      transient: strain of each start's frame
#   rheology_interval  strain between rheology records (frame_interval, warmup_strain, strains:
#                      multiples of it); episode: the env's strain_per_step
#   strains, frames_after, steady_from   strains mode (fcn_gnn/sample.py)
#   max_strain         arrest: strain after which a start that has not arrested flowed
#   protocol.*         episode: target stress sigma/sigma0 per env step (fcn_gnn/episodes.py):
#                      kind = constant | step | ramp | oscillation; stress (null: sim.stress);
#                      step: stress_after, step_strain; ramp: stress_end, ramp_start, ramp_end;
#                      oscillation: amplitude, period, phase; every level in [stress/10, 10 stress]
defaults:
  - sample_schema
  - sim: default          # presets: phi_sigma, sliding_friction, rolling_friction, strain, tiny
  - _self_

mode: steady              # steady | transient | strains | episode | arrest
n_frames: 400             # frames per run (transient: independent starts per run)
seeds: 0                  # a packing seed or a list of them ([0,1,2]); one file per seed
cache_dir: ${oc.env:FCN_CACHE,data/cache}  # $FCN_CACHE or data/cache (relative: from the launch dir); shared with fcn_gnn.train
progress: true            # tqdm progress bars
on_corrupt: raise         # raise | regenerate (a corrupt cached file)
verify: full              # full | header: how cached files are checked before reuse
checkpoint_seconds: 60    # wall time between checkpoints of a run being sampled

# Primary config of `python -m fcn_gnn.train`.  Experiments are overlays: `+exp=NAME`
# (conf/exp/*.yaml, `# @package _global_`); `exp` is deliberately not in this defaults list.
# `train_schema` is the structured config of fcn_gnn/schema.py (dataclasses registered with
# Hydra's ConfigStore): it fixes every key and type, so a misspelt key fails at composition.
defaults:
  - train_schema
  - data: default
  - model: deepgcn
  - trainer: default
  - _self_

task_name: train
# name of the experiment overlay (set by each conf/exp/*.yaml)
exp_name: default
notes: null
seed: 0
# run directory for metrics, logs, checkpoints and plots; null = Hydra's run dir
output_dir: null
# baselines evaluated beside the network on every test set (fcn_gnn.baselines.BASELINES)
baselines: [gap_exact, gap_fitted, majority]
plots: true
# write the trained model as a predictor folder <run dir>/model (FCNPredictor.load)
save_model: true

hydra:
  run:
    dir: outputs/${exp_name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/${exp_name}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
    config:
      override_dirname:
        exclude_keys: [exp, hydra/launcher, trainer.progress]

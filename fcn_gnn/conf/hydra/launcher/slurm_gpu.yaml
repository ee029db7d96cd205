# Slurm preset with one GPU per job: hydra/launcher=slurm_gpu
defaults:
  - slurm

gpus_per_node: 1
cpus_per_task: 8

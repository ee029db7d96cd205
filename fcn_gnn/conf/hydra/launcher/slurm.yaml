# Slurm preset (hydra-submitit-launcher): python -m fcn_gnn.train -m hydra/launcher=slurm ...
# Adjust partition/account for your cluster (e.g. hydra.launcher.partition=gpu).
defaults:
  - submitit_slurm

timeout_min: 240
nodes: 1
tasks_per_node: 1
cpus_per_task: 8
gpus_per_node: 0
mem_gb: 16
partition: null
account: null
qos: null
array_parallelism: 32
setup: []
additional_parameters: {}
submitit_folder: ${hydra.sweep.dir}/.submitit/%j

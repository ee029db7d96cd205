max_epochs: 300
patience: 15          # early stopping on validation loss (best weights are kept)
min_delta: 0.0
optimizer:
  _target_: torch.optim.Adam
  lr: 0.005
  weight_decay: 0.0
scheduler: {}         # constant lr; or a torch.optim.lr_scheduler node stepped per epoch, e.g. {_target_: torch.optim.lr_scheduler.CosineAnnealingLR, T_max: 40}
batch_size: 16
eval_batch_size: 8     # validation and evaluation batches: small ones are fastest on a CPU (docs/benchmarks/training.md)
device: auto          # auto | cpu | cuda | cuda:N
deterministic: true
num_threads: null     # torch.set_num_threads; null = torch default
progress: true
checkpoint_every: 1
resume: null          # path to checkpoints/last.pt, or "auto" (this run dir's last.pt)
tensorboard: true
pos_weight: null      # BCEWithLogitsLoss pos_weight
max_time_s: null      # optional wall-clock cap on training

# The fast trainer: lr 1e-2 with a cosine schedule over at most 30 epochs.  Measured against the
# constant-rate default in one call (scripts/bench/bench_train.py, configs paper_gap_h32 and
# paper_gap_h32_cosine30_lr1e-2, docs/benchmarks/training_fast.md, idle machine): 30 epochs
# instead of 80, 25 s against 70 s, test accuracy 0.9990 against 0.9991.  Use: trainer=fast.  The
# schedule spans trainer.max_epochs, so an experiment that sets max_epochs stretches it.
defaults:
  - default
  - _self_

max_epochs: 30
optimizer:
  lr: 0.01
scheduler:
  _target_: torch.optim.lr_scheduler.CosineAnnealingLR
  T_max: ${trainer.max_epochs}

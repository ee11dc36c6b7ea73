# @package hydra.sweeper
# Optuna search that minimises the validation loss returned by python -m d2coplan.train.
# Use: python -m d2coplan.train --multirun hydra/sweeper=optuna_val
defaults:
  - optuna  # hydra-optuna-sweeper's schema (sampler: tpe)
  - _self_

direction: minimize  # the entry point returns the best validation loss
study_name: d2coplan_val  # Optuna study name
storage: null  # e.g. sqlite:///optuna.db to persist the study
n_trials: 20  # runs in the study
n_jobs: 1  # runs at once (the basic launcher runs them one after the other)
params:  # search space (Hydra sweep syntax)
  train.lr: tag(log, interval(1.0e-4, 1.0e-2))  # learning rate, log-uniform
  train.weight_decay: tag(log, interval(1.0e-6, 1.0e-3))  # weight decay, log-uniform
  planner.dropout: interval(0.0, 0.5)  # dropout after the GNN

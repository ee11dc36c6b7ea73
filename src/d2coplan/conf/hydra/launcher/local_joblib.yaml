# @package hydra.launcher
# The jobs of a --multirun sweep in parallel on this machine through hydra-joblib-launcher
# (pip install -e ".[cluster]"): n_jobs processes at once, no scheduler.
# Use: python -m d2coplan.train --multirun hydra/launcher=local_joblib train.threads=1 train.lr=1e-3,5e-3
defaults:
  - joblib  # the plugin's own schema (typed: a misspelt key fails at composition)
  - _self_

n_jobs: 2  # jobs at once (-1: one per CPU core); give each train.threads=cores/n_jobs
backend: null  # joblib backend (null: loky processes, chosen by prefer)
prefer: processes  # processes: each job has its own interpreter (torch threads stay per job)
require: null  # sharedmem would force threads, which torch jobs should not share
verbose: 0  # > 0: joblib prints progress
timeout: null  # per-job limit (null: none)
pre_dispatch: 2*n_jobs  # jobs queued ahead of the running ones
batch_size: auto  # jobs handed to a worker at once
temp_folder: null  # folder for joblib's memory-mapped arguments (null: the system's temp)
max_nbytes: null  # arrays above this size are memory-mapped (null: joblib's default)
mmap_mode: r  # how memory-mapped arrays are opened

# @package hydra.launcher
# The jobs of a --multirun sweep as local processes through hydra-submitit-launcher
# (pip install -e ".[cluster]"): the same code path as slurm_gpu, without a cluster (CI runs it).
# Use: python -m d2coplan.train --multirun hydra/launcher=local_submitit train.lr=1e-3,5e-3
defaults:
  - submitit_local  # the plugin's own schema (typed: a misspelt key fails at composition)
  - _self_

timeout_min: 60  # wall-clock limit per job in minutes (submitit kills the job after it)
nodes: 1  # local jobs run on this machine
tasks_per_node: 1  # processes per job; K trains one model with K DDP ranks (gloo on CPU)
gpus_per_node: 0  # GPUs given to each job (CUDA_VISIBLE_DEVICES); 0 on a CPU machine
cpus_per_task: 1  # what a job declares; cores are not pinned, so also set train.threads
mem_gb: null  # memory a job declares (not enforced by the local executor)
stderr_to_stdout: false  # keep the job's stderr in its own file under submitit_folder
name: ${hydra.job.name}  # job name in submitit's logs
submitit_folder: ${hydra.sweep.dir}/.submitit/%j  # submitit's pickles and per-job stdout/stderr

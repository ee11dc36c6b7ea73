# @package hydra.launcher
# Slurm GPU nodes through hydra-submitit-launcher (pip install -e ".[cluster]"): each job of a
# --multirun sweep becomes one Slurm job on one GPU, submitted with sbatch by submitit.
# Use: python -m d2coplan.train --multirun experiment=paper device=auto train.resume=true
#        hydra/launcher=slurm_gpu hydra.launcher.partition=<your GPU partition>
defaults:
  - submitit_slurm  # the plugin's own schema (typed: a misspelt key fails at composition)
  - _self_

partition: null  # Slurm partition with GPUs (most clusters require one: hydra.launcher.partition=gpu)
account: null  # Slurm account to charge, where the cluster asks for one
qos: null  # quality of service, where the cluster uses them
constraint: null  # node features, e.g. a100 or h100 to pick a GPU type
nodes: 1  # nodes per job (every node runs tasks_per_node ranks; the run dir must be on a shared disk)
tasks_per_node: 1  # processes per node; K (with gpus_per_node=K): d2coplan.train trains one model on K DDP ranks
gpus_per_node: 1  # GPUs per node: rank r takes cuda:<local rank r> with device=auto
cpus_per_task: 8  # CPU cores per process: dataset generation (Expert labels) and batching
mem_gb: 64  # host memory per node in GB (the paper's 40 000 scenes take 52 MiB; batches more)
timeout_min: 1440  # wall-clock limit per job in minutes (24 h; paper scale is 1 500 epochs)
signal_delay_s: 120  # Slurm sends USR1 this many seconds before the limit (submitit requeues)
max_num_timeout: 2  # requeues after a timeout; with train.resume=true a requeued job continues from last.pt
array_parallelism: 16  # at most this many jobs of the sweep run at once
stderr_to_stdout: false  # keep the job's stderr in its own file under submitit_folder
name: ${hydra.job.name}  # Slurm job name (the entry point's name: train / evaluate)
submitit_folder: ${hydra.sweep.dir}/.submitit/%j  # submitit's pickles and per-job stdout/stderr
setup: null  # shell lines run before the job, e.g. ["source ~/d2coplan/.venv/bin/activate"]
additional_parameters: {}  # any other sbatch option, e.g. {mail-type: END, mail-user: me@lab.org}

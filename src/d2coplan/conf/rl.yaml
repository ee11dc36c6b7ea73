# Multi-agent PPO fine-tuning of D2CoPlan in TorchRL: python -m d2coplan.rl [key=value]
# Its own primary config (d2coplan.rl.config.RLConfig); reuses the world group.
defaults:
  - rl_schema  # typed schema: misspelt or ill-typed keys fail at composition
  - world: paper  # the world (conf/world); world.moving=true for moving targets
  - override hydra/job_logging: when_used  # <job>.log appears only when something is logged
  - _self_

algorithm: mappo  # mappo (centralized MultiAgentMLP critic) | ippo (per-robot critic)
reward: team  # team (shared coverage) | marginal (each robot's gain in index order)
covered_once: true  # a target counts once per episode (the actor also sees the covered window)
max_steps: 20  # T: steps per episode
n_robots: 20  # robots per episode
init: imitation  # imitation (from checkpoint) | scratch
checkpoint: null  # planner.pt of python -m d2coplan.train, or a run dir (needed by init=imitation)
dmp_checkpoint: null  # moving targets: dmp.pt of a regime run (default: the checkpoint dir's dmp.pt)
trusted_modules: []  # your own modules a custom-layer checkpoint may use (as planner.trusted_modules)
train_dmp: false  # fine-tune the DMP too (false: frozen, its weights stay bit for bit)
collector:  # TorchRL Collector
  num_envs: 8  # episodes per batch (frames_per_batch = num_envs * max_steps)
  iterations: 60  # PPO iterations (collector batches); from the default planner.pt 36 s on a quiet 2-core CPU (docs/rl.md)
ppo:  # ClipPPOLoss + GAE + Adam
  epochs: 2  # passes over each batch
  minibatch: 40  # frames per gradient step (sampled without replacement)
  clip: 0.2  # clip epsilon
  entropy: 0.0  # entropy bonus coefficient
  gamma: 1.0  # GAE discount (1: the episode's coverage)
  lmbda: 0.95  # GAE lambda
  lr: 1.0e-4  # actor learning rate
  critic_lr: 1.0e-3  # critic learning rate
  max_grad_norm: 1.0  # gradient-norm clip
  critic_warmup: 3  # first iterations train the critic only
  reward_scale: 0.0  # 0: 1 / (n_robots * world.step) for team rewards
  normalize_advantage: true  # ClipPPOLoss normalize_advantage
  kl_weight: 0.0  # loss_kl = w * KL(imitation || policy), per robot, averaged (0: none)
  bc_weight: 0.0  # loss_bc = w * cross-entropy to the imitation planner's argmax (0: none)
eval_episodes: 48  # final greedy evaluation: RL vs imitation, DG, Expert on the same episodes
eval_every: 10  # greedy evaluation every k iterations for the learning curve (0: never)
eval_curve_episodes: 8  # episodes of that evaluation
eval_seed: 777  # seed of the evaluation episodes
logger: csv  # torchrl logger: csv | tensorboard | wandb | none
progress: true  # tqdm bar with the episode coverage
resume: false  # continue from last.pt in the run dir (set hydra.run.dir to the old run)
checkpoint_every: 1  # write last.pt every k iterations
stop_after: null  # stop after this iteration (e.g. to test resume)
seed: 0  # seeds the critic, env episodes, sampling and minibatches
threads: 2  # torch intra-op threads

hydra:  # Hydra's own settings
  job:  # how each run is executed
    chdir: false  # everything is written under runtime.output_dir
  run:  # where a run writes
    dir: outputs/rl/${now:%Y-%m-%d_%H-%M-%S}

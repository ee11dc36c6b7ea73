# frozen: the planner is pre-trained (planner.checkpoint, else the static run's planner, else
# pre-trained on the episodes' truth maps: pretrain_source) and frozen; only the DMP learns, from the
# unweighted action cross-entropy vs Expert labels back-propagated through the frozen planner
# (fields of d2coplan.regimes.frozen.FrozenConfig).
defaults:
  - frozen_schema  # typed schema: misspelt or ill-typed keys fail at composition
  - _self_

name: frozen  # separate | joint | frozen
data:  # moving-target episodes, Expert-labelled on the next-step truth (cached)
  n_scenes: 800  # episodes generated (60/20/20 train/val/test)
  n_robots: 20  # robots per episode (paper: 20)
  seed: 0  # dataset seed (independent of the model seed)
  chunk: 500  # episodes labelled per chunk (part of the cache key)
  cache_dir: ${data.cache_dir}  # cache folder, shared with the static datasets
  source: static  # static: robots stand still during the history | closed_loop: states of env episodes, histories as the env's window_history
  steps: 20  # closed_loop: steps per rolled episode (one state per step, episode-major; n_scenes and the stages' train_scenes/val_scenes then count states: 48 = 2.4 episodes, so raise them)
  policy: expert  # closed_loop: who drives the robots (expert: the Expert labels on the next-step truth | dg)
  covered_once: false  # closed_loop: each target counts once; a state keeps only the targets not yet covered (the chain's input in such an episode)
pretrain_source: static  # without planner.checkpoint: static = the planner python -m d2coplan.train trains with this run's planner/data/train and static_data below (cached, reused) | episodes = pretrain below
static_data: {rollout_fraction: 0.0}  # pretrain_source=static: data fields for that planner only; no DAgger states (measured: the design card's DMP + D2CoPlan - DMP + DG fell from +15.45 to -2.77 targets with the DAgger planner, docs/results.md)
pretrain:  # planner on the episodes' ground-truth next-step maps (pretrain_source: episodes only)
  epochs: 8  # passes over the training episodes; the best-validation weights are kept
  batch_size: 16  # episodes per batch (all their robots form one graph batch)
  lr: 5.0e-3  # Adam learning rate at the start of the cosine schedule
  weight_decay: 1.0e-5  # Adam weight decay
  lr_min: 1.0e-6  # learning rate at the last epoch
  train_scenes: null  # first k training episodes only (null: the whole train split)
  val_scenes: null  # first k validation episodes only (null: the whole val split)
action_train:  # DMP through the frozen planner (paper: 5 episodes of 20 robots, 2000 epochs)
  epochs: 30  # passes over the training episodes; the best-validation weights are kept
  batch_size: 16  # episodes per batch
  lr: 1.0e-3  # Adam learning rate (at 5e-3 the DMP saturates to p = 1 on the whole window in a few epochs)
  weight_decay: 1.0e-5  # Adam weight decay
  lr_min: 1.0e-6  # learning rate at the last epoch
  train_scenes: 48  # first k training episodes only (paper: 5)
  val_scenes: 32  # first k validation episodes only
restarts: 3  # DMP initialisations (action_train each, seeds seed + 1 + r); one is kept by restart_pick (measured: one initialisation gave the chain 854.6 to 879.4 targets over 4 seeds)
restart_pick: episodes  # val_loss: the lowest validation loss | episodes: the chain covering most over pick_episodes seeded closed-loop episodes (moving, regime.data.n_robots robots; measured over episodes, N = 20: chain - DG +3.54 / +3.15 / +3.21 for seeds 0 / 1 / 2, against +3.54 / +3.25 / +1.09 by val_loss: docs/results.md)
pick_episodes: 32  # restart_pick=episodes: validation episodes per restart (about 6 s per restart at 20 robots, 2 threads: 18 s of the card's 8 min 26 s)
pick_steps: 20  # restart_pick=episodes: steps per episode
pick_seed: 4242  # restart_pick=episodes: their seed (the closed-loop benchmark's is 777)
dg_thresholds: [0.1, 0.2, 0.3, 0.4, 0.5]  # DMP + DG's belief threshold: the one covering most on the validation episodes (this DMP learns to feed the planner, not occupancy: at 0.5 DG's belief was empty for some seeds)
eval_scenes: null  # test episodes scored (null: the whole test split)
eval_batch_size: 16  # episodes per planner call while scoring

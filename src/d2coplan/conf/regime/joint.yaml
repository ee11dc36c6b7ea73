# joint: DMP and planner trained together from scratch on the action loss through the chain
# DMP -> planner (fields of d2coplan.regimes.joint.JointConfig).
defaults:
  - joint_schema  # typed schema: misspelt or ill-typed keys fail at composition
  - _self_

name: joint  # separate | joint | frozen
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
action_train:  # DMP and planner together on the action cross-entropy vs Expert labels
  epochs: 6  # passes over the training episodes; the best-validation weights are kept
  batch_size: 16  # episodes per batch (all their robots form one graph batch)
  lr: 5.0e-3  # Adam learning rate at the start of the cosine schedule
  weight_decay: 1.0e-5  # Adam weight decay
  lr_min: 1.0e-6  # learning rate at the last epoch
  train_scenes: null  # first k training episodes only (null: the whole train split)
  val_scenes: null  # first k validation episodes only (null: the whole val split)
eval_scenes: null  # test episodes scored (null: the whole test split)
eval_batch_size: 16  # episodes per planner call while scoring

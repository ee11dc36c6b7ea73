# map_then_action (examples/custom_regime/map_then_action.py): the DMP learns the map loss, then the
# action loss through the frozen pre-trained planner.
_target_: map_then_action.train  # the regime's train(ctx); its module registers the regime
name: map_then_action  # registry key (d2coplan.regimes.REGIMES)
data:  # moving-target episodes, Expert-labelled on the next-step truth (cached)
  n_scenes: 800  # episodes generated (60/20/20 train/val/test)
  n_robots: 20  # robots per episode
  seed: 0  # dataset seed
  chunk: 500  # episodes labelled per chunk
  cache_dir: ${data.cache_dir}  # cache folder, shared with the static datasets
pretrain_source: episodes  # pre-train the planner below (static: reuse the static run's planner)
pretrain: {epochs: 8, batch_size: 16, lr: 5.0e-3}  # planner on ground-truth next-step maps
map_train: {epochs: 15, batch_size: 16, lr: 5.0e-3, train_scenes: 48, val_scenes: 32}  # DMP, map loss
action_train: {epochs: 15, batch_size: 16, lr: 1.0e-3, train_scenes: 48, val_scenes: 32}  # DMP, action loss

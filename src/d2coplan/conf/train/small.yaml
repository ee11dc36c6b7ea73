# The default run's schedule: 54 epochs of 2 000 fresh scenes (2.16 M robot-samples), batch 16.
defaults:
  - train_schema  # typed schema: misspelt or ill-typed keys fail at composition
  - _self_

epochs: 54  # epochs (each on new scenes, data.fresh_per_epoch); the best-validation weights are kept
batch_size: 16  # scenes per batch (paper: 64; 4x more Adam steps per epoch in a short run)
lr: 5.0e-3  # Adam learning rate at the start of the cosine schedule
weight_decay: 1.0e-5  # Adam weight decay
lr_min: 1.0e-6  # learning rate at the end of the run (cosine annealing, one step per epoch)
resume: false  # continue from last.pt in the run dir (set hydra.run.dir to the old run)
logger: csv  # torchrl logger: csv | tensorboard | wandb | none
progress: true  # tqdm bar with loss and accuracy
eval_trials: null  # test scenes scored for coverage after training (null = the whole test split)
eval_batch_size: 256  # scenes per planner call while scoring coverage
threads: null  # torch intra-op threads (null = torch's default)
loss: regret  # expected regret under the Expert's per-action gains (+ ce_weight x cross-entropy) | cross_entropy (paper)
ce_weight: 0.2  # weight of the cross-entropy beside the expected regret (loss=regret)
closed_loop_episodes: 32  # closed-loop line after training: seeded static episodes, D2CoPlan vs DG in % of the per-step Expert (0 = off)
closed_loop_steps: 20  # its episode length T (data.n_robots robots, seed 777)
comm_drop: 0.0  # train under a lossy radio: each message of each graph round lost with this probability in the training loss, [0, 1) (validation and scoring keep every message)

# The paper's schedule (1 500 epochs); meant for a GPU.
defaults:
  - train_schema  # typed schema: misspelt or ill-typed keys fail at composition
  - _self_

epochs: 1500  # passes over the training split; the best-validation weights are kept
batch_size: 64  # scenes per batch (all their robots are one graph batch)
lr: 5.0e-3  # Adam learning rate at the start of the cosine schedule
weight_decay: 1.0e-5  # Adam weight decay
lr_min: 1.0e-6  # learning rate at the end of the run (cosine annealing, one step per epoch)
resume: false  # continue from last.pt in the run dir (set hydra.run.dir to the old run)
logger: csv  # torchrl logger: csv | tensorboard | wandb | none
progress: true  # tqdm bar with loss and accuracy
eval_trials: null  # test scenes scored for coverage after training (null = the whole test split)
eval_batch_size: 256  # scenes per planner call while scoring coverage
threads: null  # torch intra-op threads (null = torch's default)
loss: cross_entropy  # the paper: cross-entropy against the Expert's actions (| regret)
ce_weight: 0.2  # loss=regret only: weight of the cross-entropy beside the expected regret
closed_loop_episodes: 32  # closed-loop line after training: seeded static episodes, D2CoPlan vs DG in % of the per-step Expert (0 = off)
closed_loop_steps: 20  # its episode length T (data.n_robots robots, seed 777)
comm_drop: 0.0  # the paper: every message arrives (> 0: each message of each round lost with this probability in the training loss, [0, 1))

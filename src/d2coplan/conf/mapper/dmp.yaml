# Differentiable map predictor (DMP): each robot's last world.history local maps in, the next-step
# occupancy probability inside its window out (fields of d2coplan.mappers.DMPMapperConfig).
defaults:
  - dmp_schema  # typed schema: misspelt or ill-typed keys fail at composition
  - _self_

name: dmp  # mapper name (oracle | dmp); dmp hands python -m d2coplan.train to d2coplan.regimes
channels: [8, 16, 4, 2]  # output channels of the 4 conv layers (same padding); the last is free/occupied
kernel_size: 3  # conv kernel side (odd, same padding)
loss_weights: [1.0, 10.0]  # map loss: cross-entropy weights of free : occupied cells (paper 1:10)
threshold: 0.5  # DMP + DG: a cell is a believed target when its predicted probability exceeds this
crop: true  # run the DMP on the box around each robot's window only (exact inside the window)

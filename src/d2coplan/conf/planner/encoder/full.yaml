# The paper's encoder (d2coplan.nn.FullMapEncoder): the CNN over the whole G x G local map
# (memory O(N G^2): the paper's network, not a big-world one).
defaults:
  - full_schema  # typed schema (d2coplan.nn.configs.FullEncoderConfig)
  - _self_

_target_: d2coplan.nn.FullMapEncoder  # class built as encoder(in_channels, grid, step, sensing_range)
_partial_: true  # D2CoPlan supplies the world-derived sizes
channels: [4, 8, 16]  # output channels of the Conv3x3 -> ReLU -> MaxPool2 blocks (paper)
kernel_size: 3  # conv kernel side (no padding)
dropout: 0.2  # dropout after every conv block (paper)
sparse_first_conv: true  # run the first block on the robot's window only (exact, faster)

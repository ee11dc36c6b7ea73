# The crop encoder (d2coplan.nn.CropMapEncoder): the CNN over each robot's egocentric window
# (2 (step + sensing_range) + 1 = 53 cells a side) plus its position / G; learns faster on a CPU.
defaults:
  - crop_schema  # typed schema (d2coplan.nn.configs.CropEncoderConfig)
  - _self_

_target_: d2coplan.nn.CropMapEncoder  # class built as encoder(in_channels, grid, step, sensing_range)
_partial_: true  # D2CoPlan supplies the world-derived sizes
channels: [4, 8, 16]  # output channels of the Conv3x3 -> ReLU -> MaxPool2 blocks
kernel_size: 3  # conv kernel side (no padding)
dropout: 0.2  # dropout after every conv block

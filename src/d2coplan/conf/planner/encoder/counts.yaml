# The count encoder (d2coplan.nn.CountEncoder): the exact number of targets in each of the robot's
# five footprints and in sub-boxes of its window (a fixed, parameter-free layer), plus pos / G.
defaults:
  - counts_schema  # typed schema (d2coplan.nn.configs.CountEncoderConfig)
  - _self_

_target_: d2coplan.nn.CountEncoder  # class built as encoder(in_channels, grid, step, sensing_range)
_partial_: true  # D2CoPlan supplies the world-derived sizes
arm_splits: 4  # sub-boxes along each arm of the plus window
center_splits: 3  # sub-boxes along each side of the stay footprint
scale: 0.03125  # features are counts x scale (1/32)
cnn_channels: []  # [] = counts only; e.g. [4, 8, 16] adds the crop CNN's features
kernel_size: 3  # the optional CNN's kernel side
dropout: 0.2  # the optional CNN's dropout

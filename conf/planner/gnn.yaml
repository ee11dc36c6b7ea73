# The learned planner D2CoPlan: map encoder (CNN) -> aggregator (GNN) -> action selector (MLP).
defaults:
  - gnn/layer: graph_filter  # graph layer of the aggregator: graph_filter | tag | gcn | gat | sage
  - _self_

name: gnn  # planner name (gnn | expert | dg | random)
checkpoint: null  # trained model (.pt from python -m d2coplan.train) used by evaluate; null = none
encoder:  # map encoder (CNN over each robot's local coverage map)
  kind: crop  # crop (egocentric 53x53 crop + pos: learns faster on CPU) | full (paper: whole G x G)
  channels: [4, 8, 16]  # output channels of the Conv3x3 -> ReLU -> MaxPool2 blocks
  kernel_size: 3  # conv kernel side (no padding)
  dropout: 0.2  # dropout after every conv block
gnn:  # distributed feature aggregator (graph layers over the communication graph)
  features: [512, 128]  # output features of each graph layer (ReLU between)
  k_hops: 1  # K: communication hops per layer (K + 1 filter taps)
  # gnn.layer is filled by the planner/gnn/layer group (a Hydra partial, see its options)
head:  # local action selector (MLP -> 5 logits)
  hidden: []  # hidden widths of the action-selector MLP ([] = one linear layer, as in the paper)
dropout: 0.2  # dropout after the GNN

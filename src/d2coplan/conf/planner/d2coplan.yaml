# The learned planner D2CoPlan: map encoder (CNN) -> aggregator (GNN) -> action selector (MLP).
# Each part is a Hydra partial of a class (its _target_), built with the world's sizes by D2CoPlan.
defaults:
  - d2coplan_schema  # typed schema (d2coplan.planners.base.D2CoPlanSchema)
  - encoder: crop  # map encoder: crop (egocentric 53x53 window + pos) | full (paper: whole G x G)
  - gnn/layer: graph_filter  # graph layer of the aggregator: graph_filter | tag | gcn | gat | sage
  - _self_

name: d2coplan  # planner name (d2coplan | expert | dg | random); planner=gnn is an alias
checkpoint: null  # trained model (.pt from python -m d2coplan.train) used by evaluate; null = none
gnn:  # distributed feature aggregator (graph layers over the communication graph)
  features: [512, 128]  # output features of each graph layer (ReLU between)
  k_hops: 1  # K: communication hops per layer (K + 1 filter taps)
  # gnn.layer is filled by the planner/gnn/layer group (a Hydra partial, see its options)
head:  # local action selector (MLP -> 5 logits), d2coplan.nn.ActionHead
  hidden: []  # hidden widths of the action-selector MLP ([] = one linear layer, as in the paper)
dropout: 0.2  # dropout after the GNN

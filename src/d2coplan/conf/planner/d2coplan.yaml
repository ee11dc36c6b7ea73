# The learned planner D2CoPlan: map encoder -> aggregator (graph layers) -> action selector.
# Each part is a Hydra partial of a class (its _target_), built with the world's sizes by D2CoPlan.
# The default is the recipe measured to reach DG (README "What the default run gives"); the
# paper's network is experiment=paper (full-map CNN encoder, graph filter [512, 128]).
defaults:
  - d2coplan_schema  # typed schema (d2coplan.planners.base.D2CoPlanConfig)
  - encoder: counts  # map encoder: counts (exact footprint counts) | crop (CNN on the window) | full (paper)
  - gnn/layer: greedy  # graph layer: greedy | offset | graph_filter (paper) | tag | gcn | gat | sage
  #   or any PyG conv: planner.gnn.layer._target_=torch_geometric.nn.GATv2Conv (d2coplan.nn.layer_args)
  - gnn/edges: pair_overlaps  # edge features for layers taking edge_attr: pair_overlaps | none
  - _self_

name: d2coplan  # planner name (d2coplan | expert | dg | random); planner=gnn is an alias
checkpoint: null  # trained model (.pt from python -m d2coplan.train) used by evaluate; null = none
gnn:  # distributed feature aggregator (graph layers over the communication graph)
  features: [256, 128]  # output features of each graph layer (ReLU between); paper: [512, 128]
  k_hops: 1  # K: communication hops per layer (K + 1 filter taps)
  # gnn.layer and gnn.edges are filled by their groups (Hydra partials, see their options)
head:  # local action selector (MLP -> 5 logits), d2coplan.nn.ActionHead
  hidden: []  # hidden widths of the action-selector MLP ([] = one linear layer, as in the paper)
dropout: 0.2  # dropout after the GNN

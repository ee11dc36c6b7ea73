# No edge features: layers whose forward takes edge_attr are called without it, and get no
# edge_dim (GreedyConv, OffsetConv and GINEConv need edge features and refuse this option).
defaults:
  - none_schema  # typed schema (d2coplan.nn.configs.NoEdgesConfig)
  - _self_

_target_: null  # no edge module (D2CoPlan(edges=False))

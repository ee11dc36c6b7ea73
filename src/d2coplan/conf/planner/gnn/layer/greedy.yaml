# GreedyConv (d2coplan.nn.GreedyConv): an offset-aware message (both robots' features and the edge
# features) plus the gain each robot expects to lose to a neighbour's overlapping footprints.
defaults:
  - greedy_schema  # typed schema (d2coplan.nn.configs.GreedyLayerConfig)
  - _self_

_target_: d2coplan.nn.GreedyConv  # class called as layer(in_channels, out_channels, **kwargs)
_partial_: true  # instantiate to a partial; D2CoPlan supplies the channel sizes
edge_dim: 28  # edge feature width (planner/gnn/edges=pair_overlaps: 3 + 25)
hidden: 128  # message width
aggr: sum  # neighbourhood aggregation

# GreedyConv (d2coplan.nn.GreedyConv): an offset-aware message (both robots' features and the edge
# features) plus the gain each robot expects to lose to a neighbour's overlapping footprints.
defaults:
  - greedy_schema  # typed schema (d2coplan.nn.configs.GreedyLayerConfig)
  - _self_

_target_: d2coplan.nn.GreedyConv  # class called as layer(in_channels, out_channels, **kwargs)
_partial_: true  # instantiate to a partial; D2CoPlan supplies the channel sizes
edge_dim: 28  # edge feature width: must equal planner/gnn/edges' (pair_overlaps: 3 + 25)
hidden: 128  # message width
aggr: sum  # neighbourhood aggregation
# With another _target_ (e.g. planner.gnn.layer._target_=torch_geometric.nn.GraphConv) only the
# keys its constructor takes are passed: aggr to every MessagePassing; edge_dim (the edges' width)
# to convs whose forward takes edge_attr; hidden to GINConv/GINEConv/EdgeConv as the width of
# their default nn, Linear(in, hidden) -> ReLU -> Linear(hidden, out). See d2coplan.nn.layer_args.

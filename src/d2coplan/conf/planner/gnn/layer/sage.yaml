# PyG SAGEConv: mean aggregation over the 1-hop neighbours plus a root weight.
defaults:
  - sage_schema  # typed schema: misspelt or ill-typed keys fail at composition
  - _self_

_target_: torch_geometric.nn.SAGEConv  # class called as layer(in_channels, out_channels, **kwargs)
_partial_: true  # instantiate to a partial; D2CoPlan supplies the channel sizes
aggr: mean  # neighbourhood aggregation: mean | max | sum

# PyG TAGConv without normalisation: the same K-tap filter on the edge-weighted shift operator.
defaults:
  - tag_schema  # typed schema: misspelt or ill-typed keys fail at composition
  - _self_

_target_: torch_geometric.nn.TAGConv  # class called as layer(in_channels, out_channels, **kwargs)
_partial_: true  # instantiate to a partial; D2CoPlan supplies the channel sizes
normalize: false  # use the graph shift operator's edge weights as they are

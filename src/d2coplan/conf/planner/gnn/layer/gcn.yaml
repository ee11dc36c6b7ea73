# PyG GCNConv (Kipf & Welling): one hop, symmetric normalisation with self-loops.
defaults:
  - gcn_schema  # typed schema: misspelt or ill-typed keys fail at composition
  - _self_

_target_: torch_geometric.nn.GCNConv  # class called as layer(in_channels, out_channels, **kwargs)
_partial_: true  # instantiate to a partial; D2CoPlan supplies the channel sizes

# PyG GATConv: attention over the 1-hop neighbours.
defaults:
  - gat_schema  # typed schema: misspelt or ill-typed keys fail at composition
  - _self_

_target_: torch_geometric.nn.GATConv  # class called as layer(in_channels, out_channels, **kwargs)
_partial_: true  # instantiate to a partial; D2CoPlan supplies the channel sizes
heads: 1  # attention heads (concatenated; 1 keeps out_channels as configured)
# edge_dim is not a key: GATConv takes edge_attr, so it gets planner/gnn/edges' width (none: no edges)

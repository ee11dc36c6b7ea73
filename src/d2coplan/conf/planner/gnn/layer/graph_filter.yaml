# The paper's K-tap graph filter y = sum_k S^k x H_k (Li et al. 2020); K = planner.gnn.k_hops.
defaults:
  - graph_filter_schema  # typed schema: misspelt or ill-typed keys fail at composition
  - _self_

_target_: d2coplan.nn.GraphFilter  # class called as layer(in_channels, out_channels, **kwargs)
_partial_: true  # instantiate to a partial; D2CoPlan supplies the channel sizes

# Edge features (d2coplan.nn.PairOverlaps) for edge j -> i, computed by robot i from its own window
# and the neighbour's cell: offset / comm_range, distance / comm_range, and the targets in each of
# the 25 footprint pairs footprint_i(a) & footprint_j(b). Used only by layers taking edge_attr.
defaults:
  - pair_overlaps_schema  # typed schema (d2coplan.nn.configs.EdgesConfig)
  - _self_

_target_: d2coplan.nn.PairOverlaps  # built as edges(step, sensing_range, comm_range)
_partial_: true  # D2CoPlan supplies the world-derived sizes
scale: 0.03125  # overlap counts x scale (1/32)
overlaps: true  # false: offset and distance only (3 features)

"""The coverage world: scenes, geometry, the communication graph (no learning code here)."""

from .config import WorldConfig
from .geometry import (
    ACTION_DIRECTIONS,
    ACTION_NAMES,
    N_ACTIONS,
    box_mask,
    check_actions,
    chosen_footprints,
    coverage,
    coverage_mask,
    footprints,
    local_map_masks,
    local_maps,
    next_cells,
    union_mask,
)
from .graph import adjacency, graph_shift, shift_operator, to_edge_index
from .scenes import (
    Scenes,
    check_scenes,
    mixture_density,
    mixture_weights,
    sample_robots,
    sample_scenes,
    sample_targets,
)

__all__ = [
    "ACTION_DIRECTIONS",
    "ACTION_NAMES",
    "N_ACTIONS",
    "Scenes",
    "WorldConfig",
    "adjacency",
    "box_mask",
    "check_actions",
    "check_scenes",
    "chosen_footprints",
    "coverage",
    "coverage_mask",
    "footprints",
    "graph_shift",
    "local_map_masks",
    "local_maps",
    "mixture_density",
    "mixture_weights",
    "next_cells",
    "sample_robots",
    "sample_scenes",
    "sample_targets",
    "shift_operator",
    "to_edge_index",
    "union_mask",
]

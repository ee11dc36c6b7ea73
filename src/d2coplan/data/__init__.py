"""Labelled datasets (scenes + Expert actions) and PyG batches."""

from ..batch import graph_batch, scenes_to_batch
from .dataset import (
    SceneDataset,
    cache_key,
    generate,
    load_or_generate,
    pack_targets,
    unpack_targets,
)
from .moving import MovingDataset, episodes_to_batch, generate_moving, load_or_generate_moving
from .rollout import ROLLOUT_POLICIES, labelled_states, rollout_policy, rollout_states

__all__ = [
    "MovingDataset",
    "ROLLOUT_POLICIES",
    "labelled_states",
    "rollout_policy",
    "rollout_states",
    "episodes_to_batch",
    "generate_moving",
    "load_or_generate_moving",
    "SceneDataset",
    "cache_key",
    "generate",
    "graph_batch",
    "load_or_generate",
    "pack_targets",
    "scenes_to_batch",
    "unpack_targets",
]

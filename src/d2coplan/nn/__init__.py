"""Neural modules of D2CoPlan (no config, no files): encoders, graph filter, head, the planner net."""

from .checkpoint import (
    CheckpointError,
    load_model,
    load_state_dict_checked,
    read_checkpoint,
    save_checkpoint,
    write_checkpoint,
)
from .counts import CountEncoder, FootprintCounts, PairOverlaps
from .dmp import DMP, DMPPlanner, map_iou, occupancy_probability, weighted_map_loss
from .dropout import Dropout, dropout
from .encoder import CropMapEncoder, FullMapEncoder, MapEncoder, conv_pool_sizes, crop_boxes
from .graph_filter import GraphFilter, graph_filter_dense
from .greedy_conv import GreedyConv
from .head import ActionHead
from .lossy import check_lossy, layer_rounds, lossy_layer, message_rounds
from .model import D2CoPlan
from .offset_conv import OffsetConv
from .perf import deterministic_kernels, flush_denormals, keep_freed_memory
from .specs import UnsafeTargetError, from_spec, register, resolve_target, to_spec

__all__ = [
    "DMP",
    "DMPPlanner",
    "map_iou",
    "occupancy_probability",
    "weighted_map_loss",
    "ActionHead",
    "CropMapEncoder",
    "D2CoPlan",
    "Dropout",
    "GraphFilter",
    "MapEncoder",
    "CheckpointError",
    "CountEncoder",
    "FootprintCounts",
    "GreedyConv",
    "OffsetConv",
    "PairOverlaps",
    "FullMapEncoder",
    "UnsafeTargetError",
    "from_spec",
    "read_checkpoint",
    "register",
    "resolve_target",
    "to_spec",
    "write_checkpoint",
    "conv_pool_sizes",
    "crop_boxes",
    "dropout",
    "graph_filter_dense",
    "deterministic_kernels",
    "flush_denormals",
    "keep_freed_memory",
    "load_model",
    "load_state_dict_checked",
    "save_checkpoint",
    "check_lossy",
    "layer_rounds",
    "lossy_layer",
    "message_rounds",
]

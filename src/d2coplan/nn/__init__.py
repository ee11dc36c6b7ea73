"""Neural modules of D2CoPlan (no config, no files): encoders, graph filter, head, the planner net."""

from .checkpoint import load_model, load_state_dict_checked, save_checkpoint
from .dmp import DMP, DMPPlanner, map_iou, occupancy_probability, weighted_map_loss
from .dropout import Dropout, dropout
from .encoder import CropMapEncoder, MapEncoder, conv_pool_sizes, crop_boxes
from .graph_filter import GraphFilter, graph_filter_dense
from .head import ActionHead
from .layers import build_layer, layer_spec, resolve
from .model import D2CoPlan
from .perf import keep_freed_memory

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
    "build_layer",
    "conv_pool_sizes",
    "crop_boxes",
    "dropout",
    "graph_filter_dense",
    "keep_freed_memory",
    "layer_spec",
    "load_model",
    "load_state_dict_checked",
    "resolve",
    "save_checkpoint",
]

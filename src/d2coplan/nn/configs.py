"""Config dataclasses of the network's parts, each carrying the ``_target_`` it builds.

Plain dataclasses (no Hydra import): ``d2coplan.configs`` stores them in Hydra's ConfigStore, and
each YAML under ``conf/planner/encoder`` and ``conf/planner/gnn/layer`` opts into its schema, so a
misspelt or ill-typed key fails at composition. They are partials (``_partial_: true``): the sizes
known only at build time (grid, window, channel widths) are given by :class:`~d2coplan.nn.D2CoPlan`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ..registry import Entry, Registry


@dataclass
class CropEncoderConfig:
    """The crop encoder (``planner/encoder=crop``): CNN over the egocentric window, plus ``pos/G``."""

    _target_: str = "d2coplan.nn.CropMapEncoder"  # class built as encoder(in_channels, grid, step, sensing_range)
    _partial_: bool = True  # D2CoPlan supplies the world-derived sizes
    channels: list[int] = field(default_factory=lambda: [4, 8, 16])  # Conv3x3 -> MaxPool2 blocks
    kernel_size: int = 3  # conv kernel side (no padding)
    dropout: float = 0.2  # dropout after every conv block

    def __post_init__(self) -> None:
        if not self.channels or min(self.channels) < 1:
            raise ValueError(
                f"planner.encoder.channels={list(self.channels)} is out of range; allowed: a "
                "non-empty list of channel counts >= 1"
            )
        if self.kernel_size < 1:
            raise ValueError(f"planner.encoder.kernel_size={self.kernel_size}; allowed: >= 1")
        if not 0.0 <= float(self.dropout) < 1.0:
            raise ValueError(f"planner.encoder.dropout={self.dropout}; allowed: [0, 1)")


@dataclass
class FullEncoderConfig(CropEncoderConfig):
    """The paper's encoder over the whole ``G x G`` local map (``planner/encoder=full``)."""

    _target_: str = "d2coplan.nn.FullMapEncoder"
    sparse_first_conv: bool = True  # run the first block on the window only (exact, faster)


@dataclass
class CountEncoderConfig:
    """The count encoder (``planner/encoder=counts``): the exact targets in each action footprint
    and in sub-boxes of the window, computed from the robot's own window (no parameters)."""

    _target_: str = (
        "d2coplan.nn.CountEncoder"  # built as encoder(in_channels, grid, step, sensing_range)
    )
    _partial_: bool = True
    arm_splits: int = 4  # sub-boxes along each arm of the plus window
    center_splits: int = 3  # sub-boxes along each side of the stay footprint
    scale: float = 0.03125  # features are counts x scale (1/32)
    cnn_channels: list[int] = field(default_factory=list)  # [] = counts only; else a crop CNN too
    kernel_size: int = 3  # the optional CNN's kernel
    dropout: float = 0.2  # the optional CNN's dropout


@dataclass
class EdgesConfig:
    """Edge features (``planner/gnn/edges=pair_overlaps``): neighbour offset / comm_range, distance
    and the exact targets of each of the 25 footprint pairs, from the receiver's own window."""

    _target_: str = "d2coplan.nn.PairOverlaps"  # built as edges(step, sensing_range, comm_range)
    _partial_: bool = True
    scale: float = 0.03125  # overlap counts x scale
    overlaps: bool = True  # false: offset and distance only (3 features)


@dataclass
class NoEdgesConfig:
    """No edge features (``planner/gnn/edges=none``): layers taking ``edge_attr`` get none."""

    _target_: str | None = None  # no edge module (D2CoPlan(edges=False))


@dataclass
class GraphFilterConfig:
    """A graph layer: any ``MessagePassing`` class as ``_target_`` (``planner/gnn/layer=graph_filter``).

    ``planner.gnn.layer._target_=<class>`` works from any option: the option's keys are fitted to
    the class's constructor (:func:`~d2coplan.nn.layer_args.layer_kwargs`), ``edge_dim`` comes
    from the edge features for convs taking ``edge_attr``, and ``GINEConv``-like convs get a
    default ``nn`` MLP of width ``hidden``.
    """

    _target_: str = "d2coplan.nn.GraphFilter"  # built as layer(in_channels, out_channels[, K])
    _partial_: bool = True  # D2CoPlan supplies the channel sizes (and K = gnn.k_hops)


@dataclass
class TAGLayerConfig(GraphFilterConfig):
    _target_: str = "torch_geometric.nn.TAGConv"
    normalize: bool = False  # use the graph shift operator's edge weights as they are


@dataclass
class GCNLayerConfig(GraphFilterConfig):
    _target_: str = "torch_geometric.nn.GCNConv"


@dataclass
class GATLayerConfig(GraphFilterConfig):
    _target_: str = "torch_geometric.nn.GATConv"
    heads: int = 1  # attention heads (concatenated; 1 keeps out_channels)


@dataclass
class SAGELayerConfig(GraphFilterConfig):
    _target_: str = "torch_geometric.nn.SAGEConv"
    aggr: str = "mean"  # neighbourhood aggregation: mean | max | sum


@dataclass
class OffsetLayerConfig(GraphFilterConfig):
    _target_: str = "d2coplan.nn.OffsetConv"
    edge_dim: int = 28  # width of the edge features (PairOverlaps: 3 + 25)
    hidden: int = 128  # message width
    aggr: str = "sum"  # neighbourhood aggregation


@dataclass
class GreedyLayerConfig(OffsetLayerConfig):
    """OffsetConv plus the gain each robot expects to lose to a neighbour's footprint overlaps."""

    _target_: str = "d2coplan.nn.GreedyConv"


@dataclass
class HeadConfig:
    """The local action selector: a linear layer (paper) or an MLP."""

    _target_: str = "d2coplan.nn.ActionHead"  # built as head(in_features, n_actions)
    _partial_: bool = True
    hidden: list[int] = field(default_factory=list)  # hidden widths ([] = one linear layer)


ENCODER_CONFIGS = Registry(
    "encoder",
    {
        "crop": Entry(CropEncoderConfig, None),
        "full": Entry(FullEncoderConfig, None),
        "counts": Entry(CountEncoderConfig, None),
    },
)
"""``planner/encoder/<name>.yaml`` -> its schema (built from the schema's ``_target_``)."""

LAYER_CONFIGS = Registry(
    "graph layer",
    {
        "graph_filter": Entry(GraphFilterConfig, None),
        "tag": Entry(TAGLayerConfig, None),
        "gcn": Entry(GCNLayerConfig, None),
        "gat": Entry(GATLayerConfig, None),
        "sage": Entry(SAGELayerConfig, None),
        "offset": Entry(OffsetLayerConfig, None),
        "greedy": Entry(GreedyLayerConfig, None),
    },
)
"""``planner/gnn/layer/<name>.yaml`` -> its schema (the group stays open to any MessagePassing)."""

EDGE_CONFIGS = Registry(
    "edges",
    {"pair_overlaps": Entry(EdgesConfig, None), "none": Entry(NoEdgesConfig, None)},
)
"""``planner/gnn/edges/<name>.yaml`` -> its schema (``none``: no edge features; a ``null`` group,
as in ``experiment=paper``: offset and distance for the layers that take ``edge_attr``)."""

EncoderConfig = CropEncoderConfig
"""Former name of :class:`CropEncoderConfig` (the crop encoder's config)."""

LayerConfig = GraphFilterConfig
"""Former name of :class:`GraphFilterConfig` (the paper's graph filter)."""

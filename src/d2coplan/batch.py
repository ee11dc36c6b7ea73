"""Scenes to PyG batches at the tensor level (one graph per scene, nodes = robots)."""

from __future__ import annotations

import torch
from torch_geometric.data import Batch

from .world import Scenes, WorldConfig, shift_operator, sparse_shift_operator, to_edge_index
from .world.neighbors import SPARSE_MIN_ROBOTS
from .world.windows import local_windows


def graph_batch(
    config: WorldConfig,
    robots: torch.Tensor,
    x: torch.Tensor | None = None,
    y: torch.Tensor | None = None,
    local_window: torch.Tensor | None = None,
    sparse: bool | None = None,
) -> Batch:
    """PyG ``Batch`` from robots ``[B, N, 2]`` and node inputs: full maps ``x [B, N, C, G, G]`` and/or
    egocentric windows ``local_window [B, N, C, W, W]``.

    Holds ``x [B*N, C, G, G]`` and/or ``local_window [B*N, C, W, W]``, ``pos [B*N, 2]`` (float
    cells), ``edge_index``/``edge_weight`` (the graph shift operator), ``y [B*N]`` when given,
    ``batch`` and ``ptr``; built without per-scene ``Data`` objects since every scene has the same
    team size. The shift operator comes from the dense path (``N x N`` adjacency, ``eigvalsh``)
    or, with ``sparse`` (default: when ``N > SPARSE_MIN_ROBOTS``), from the cell-list edge list
    and Lanczos (:func:`~d2coplan.world.sparse_shift_operator`): the same edges and weights.
    """
    b, n = robots.shape[:2]
    if x is None and local_window is None:
        raise ValueError("graph_batch needs node inputs: x (full maps) or local_window")
    ref = x if x is not None else local_window
    if sparse is None:
        sparse = n > SPARSE_MIN_ROBOTS
    if sparse:
        edge_index, edge_weight = sparse_shift_operator(config, robots, method="cells")
    else:
        edge_index, edge_weight = to_edge_index(shift_operator(config, robots))
    fields = {
        "pos": robots.reshape(b * n, 2).float().to(ref.device),
        "edge_index": edge_index.to(ref.device),
        "edge_weight": edge_weight.to(ref.device),
        "batch": torch.arange(b, device=ref.device).repeat_interleave(n),
        "ptr": torch.arange(0, (b + 1) * n, n, device=ref.device),
    }
    if x is not None:
        fields["x"] = x.reshape(b * n, *x.shape[2:])
    if local_window is not None:
        fields["local_window"] = local_window.reshape(b * n, *local_window.shape[2:])
    if y is not None:
        fields["y"] = y.reshape(b * n).long()
    out = Batch(**fields)
    out._num_graphs = b
    return out


def scenes_to_batch(
    config: WorldConfig,
    scenes: Scenes,
    labels: torch.Tensor | None = None,
    maps: torch.Tensor | None = None,
) -> Batch:
    """Batch of B scenes: ``local_window`` = each robot's local map as an egocentric window
    ``[B*N, 1, W, W]`` (memory grows with robots x window, not robots x grid), or ``x`` = ``maps``
    when given as full maps ``[B, N, C, G, G]``; ``y`` = ``labels [B, N]`` when given."""
    if maps is not None:
        return graph_batch(config, scenes.robots, maps, labels)
    win = local_windows(config, scenes.robots, scenes.targets)[:, :, None].float()
    return graph_batch(config, scenes.robots, y=labels, local_window=win)

"""Scenes to PyG batches at the tensor level (one graph per scene, nodes = robots)."""

from __future__ import annotations

import torch
from torch_geometric.data import Batch

from ..world import Scenes, WorldConfig, local_maps, shift_operator, to_edge_index


def graph_batch(
    config: WorldConfig,
    robots: torch.Tensor,
    x: torch.Tensor,
    y: torch.Tensor | None = None,
) -> Batch:
    """PyG ``Batch`` from robots ``[B, N, 2]`` and node inputs ``x [B, N, C, G, G]``.

    Holds ``x [B*N, C, G, G]``, ``pos [B*N, 2]`` (float cells), ``edge_index``/``edge_weight`` (the
    graph shift operator), ``y [B*N]`` when given, ``batch`` and ``ptr``; built without per-scene
    ``Data`` objects since every scene has the same team size.
    """
    b, n = robots.shape[:2]
    edge_index, edge_weight = to_edge_index(shift_operator(config, robots))
    fields = {
        "x": x.reshape(b * n, *x.shape[2:]),
        "pos": robots.reshape(b * n, 2).float(),
        "edge_index": edge_index.to(x.device),
        "edge_weight": edge_weight.to(x.device),
        "batch": torch.arange(b, device=x.device).repeat_interleave(n),
        "ptr": torch.arange(0, (b + 1) * n, n, device=x.device),
    }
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
    """Batch of B scenes with ``x`` = local coverage maps ``[B*N, 1, G, G]`` (or ``maps`` given as
    ``[B, N, C, G, G]``), ``y`` = ``labels [B, N]`` when given."""
    if maps is None:
        maps = local_maps(config, scenes)[:, :, None]
    return graph_batch(config, scenes.robots, maps, labels)

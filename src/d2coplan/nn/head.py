"""The local action selector: node features to action logits."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn


class ActionHead(nn.Module):
    """Linear layer (the paper) or an MLP with ReLU hidden layers: ``[n, F] -> [n, A]``."""

    def __init__(self, in_features: int, n_actions: int = 5, hidden: Sequence[int] = ()) -> None:
        super().__init__()
        sizes = (in_features, *(int(h) for h in hidden), n_actions)
        layers: list[nn.Module] = []
        for i in range(len(sizes) - 1):
            if i > 0:
                layers.append(nn.ReLU())
            layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        self.net = nn.Sequential(*layers)
        self.in_features, self.n_actions, self.hidden = in_features, n_actions, tuple(sizes[1:-1])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Action logits ``[n, A]`` from node features ``[n, F]``."""
        return self.net(x)

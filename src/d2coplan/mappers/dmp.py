"""The DMP mapper: the map predictor's next-step occupancy probability inside each robot's window.

DMP + DG gets the believed targets: the union over robots of the cells whose predicted probability
exceeds ``threshold`` inside the robot's own window, as bool occupancy. The world counts targets
(a cell may hold several) but the DMP predicts occupancy, as in the paper, so a believed cell counts
as one target in DG's gains; coverage is still scored on the true counts. DG then runs on that
union; since DG reads the neighbourhood's targets from one global map, a robot's greedy may also
see a cell predicted only by a non-neighbour whose window overlaps a neighbour's footprint (a small
leak, kept for DG's speed).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import nn

from ..nn.dmp import DMP
from ..world import Scenes, WorldConfig, local_map_masks
from ..world.motion import Episodes, observation_history
from ..world.windows import local_windows, plus_mask, windows_union


@dataclass
class DMPMapperConfig:
    """``conf/mapper/dmp.yaml``: the DMP's architecture, its map loss and DMP + DG's threshold."""

    _target_: str = "d2coplan.mappers.DMPMapper"  # built as DMPMapper(dmp, world, threshold)
    name: str = "dmp"  # mapper name (registry key)
    channels: list[int] = field(default_factory=lambda: [8, 16, 4, 2])  # conv output channels
    kernel_size: int = 3  # conv kernel side (same padding)
    loss_weights: list[float] = field(default_factory=lambda: [1.0, 10.0])  # free : occupied
    threshold: float = 0.5  # DMP + DG: a cell is a believed target above this probability
    crop: bool = True  # run the DMP on the window's box only (exact inside the window, faster)

    def __post_init__(self) -> None:
        if len(self.loss_weights) != 2:
            raise ValueError(f"mapper.loss_weights={self.loss_weights} must be [free, occupied]")
        if not 0.0 <= float(self.threshold) < 1.0:
            raise ValueError(f"mapper.threshold={self.threshold} is out of range; allowed: [0, 1)")

    def build(self, world: WorldConfig, dmp: nn.Module | None = None) -> DMPMapper:
        """The mapper around a trained ``dmp`` (a fresh, untrained one when ``None``)."""
        return DMPMapper(self.make_dmp(world) if dmp is None else dmp, world, self.threshold)

    def make_dmp(self, world: WorldConfig) -> nn.Module:
        """A fresh DMP for ``world`` (history length, window)."""

        window = world.step + world.sensing_range if self.crop else None
        return DMP(world.history, self.channels, self.kernel_size, window=window)


class DMPMapper:
    """The DMP's next-step occupancy probability inside each robot's window.

    Args:
        dmp: a :class:`~d2coplan.nn.dmp.DMP` (run in eval mode without gradients here).
        config: the world (windows and the history length).
        threshold: a cell is a believed target for classical planners when its probability exceeds it.
        chunk: robots run through the DMP at once (memory bound).
    """

    name = "dmp"

    def __init__(
        self, dmp: nn.Module, config: WorldConfig, threshold: float = 0.5, chunk: int = 512
    ) -> None:
        if not 0.0 <= float(threshold) < 1.0:
            raise ValueError(f"threshold={threshold} is out of range; allowed: [0, 1)")
        self.dmp, self.config, self.threshold, self.chunk = dmp, config, float(threshold), chunk

    @torch.no_grad()
    def _chunked(self, fn, *per_robot: torch.Tensor) -> torch.Tensor:
        """``fn`` on ``chunk`` robots at a time (tensors of ``[B*N, ...]`` moved to the DMP's
        device), the DMP in eval mode without gradients; the results concatenated on the CPU."""
        was_training = self.dmp.training
        self.dmp.eval()
        try:
            dev = next(self.dmp.parameters()).device
            out = [
                fn(*(t[i : i + self.chunk].to(dev) for t in per_robot)).cpu()
                for i in range(0, per_robot[0].shape[0], self.chunk)
            ]
        finally:
            self.dmp.train(was_training)
        return torch.cat(out)

    def maps(self, episodes: Episodes) -> torch.Tensor:
        """Occupied probability, zero outside each robot's window: float ``[B, N, 1, G, G]``; the DMP
        reads each robot's observed history of target counts."""
        b, n, g = episodes.batch_size[0], episodes.n_robots, self.config.grid
        hist = observation_history(self.config, episodes).reshape(b * n, -1, g, g)
        window = local_map_masks(self.config, episodes.robots).reshape(b * n, 1, g, g)
        pos = episodes.robots.reshape(b * n, 2)
        out = self._chunked(lambda x, m, p: self.dmp.occupancy(x, m, pos=p), hist, window, pos)
        return out.view(b, n, 1, g, g)

    def windows(self, episodes: Episodes) -> torch.Tensor:
        """The same probabilities on each robot's egocentric window: float ``[B, N, 1, W, W]``
        (zero outside the plus window), from its history windows; memory O(N W^2), not O(N G^2).

        Equals :meth:`maps` cropped around each robot (the DMP runs on the window plus a zero halo,
        :meth:`~d2coplan.nn.dmp.DMP.forward_window`).
        """
        b, n, c = episodes.batch_size[0], episodes.n_robots, self.config
        hist = local_windows(c, episodes.robots, episodes.counts[:, :-1])  # [B, N, H, W, W]
        w = hist.shape[-1]
        plus = plus_mask(c)

        def occupancy(x: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
            return self.dmp.occupancy_window(x.float(), p, c.grid, plus.to(x.device))

        out = self._chunked(
            occupancy, hist.reshape(b * n, -1, w, w), episodes.robots.reshape(b * n, 2)
        )
        return out.view(b, n, 1, w, w)

    def belief(self, episodes: Episodes) -> Scenes:
        """Believed targets, bool ``[B, G, G]``: union over robots of the cells whose probability
        exceeds ``threshold`` in their windows; a believed cell counts as one target (the DMP
        predicts occupancy). Built from :meth:`windows` (memory O(G^2 + N W^2))."""
        return self.beliefs(episodes, [self.threshold])[0]

    def beliefs(self, episodes: Episodes, thresholds: list[float]) -> list[Scenes]:
        """:meth:`belief` at each of ``thresholds`` (targets bool ``[B, G, G]`` each), from one
        pass of the DMP."""
        prob = self.windows(episodes)[:, :, 0]  # [B, N, W, W]
        return [
            Scenes(
                targets=windows_union(self.config, prob > float(t), episodes.robots),
                robots=episodes.robots,
                batch_size=episodes.batch_size,
            )
            for t in thresholds
        ]

    def __repr__(self) -> str:
        return f"DMPMapper(threshold={self.threshold})"

"""Tiny world, tiny imitation checkpoint and tiny RL configs shared by the tests/test_rl*.py files."""

from __future__ import annotations

import functools
from pathlib import Path

import torch

from d2coplan.nn import D2CoPlan
from d2coplan.nn.checkpoint import save_checkpoint
from d2coplan.nn.encoder import CropMapEncoder
from d2coplan.world import WorldConfig

WORLD = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=12.0)


def tiny_model(seed: int = 0) -> D2CoPlan:
    """A small crop-encoder D2CoPlan with spread-out logits (so argmax ties are unlikely)."""
    torch.manual_seed(seed)
    model = D2CoPlan(
        grid=WORLD.grid,
        encoder=functools.partial(CropMapEncoder, channels=[4, 8, 16], kernel_size=3),
        gnn_features=[16, 8],
        step=WORLD.step,
        sensing_range=WORLD.sensing_range,
    )
    with torch.no_grad():
        model.head.net[-1].weight.mul_(5.0)
    return model.eval()


def tiny_checkpoint(path: Path, seed: int = 0) -> Path:
    """A ``planner.pt`` of :func:`tiny_model` with its world."""
    return save_checkpoint(path, tiny_model(seed), extra={"world": WORLD.to_dict()})


def tiny_rl_config(checkpoint: Path, **kw):
    """An RLConfig of a few seconds (3 robots, 3 steps, 2 envs)."""
    from d2coplan.rl.config import CollectorConfig, PPOConfig, RLConfig

    base = dict(
        world=WORLD.to_dict(),
        n_robots=3,
        max_steps=3,
        checkpoint=None if checkpoint is None else str(checkpoint),
        collector=CollectorConfig(num_envs=2, iterations=4),
        ppo=PPOConfig(epochs=1, minibatch=3, critic_warmup=1, lr=1e-3),
        eval_every=0,
        eval_episodes=0,
        logger="none",
        progress=False,
        threads=1,
    )
    base.update(kw)
    return RLConfig(**base)

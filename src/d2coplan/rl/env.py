"""The RL environment: ``CoverageEnv`` with TorchRL's reward transforms, seeds and coverage."""

from __future__ import annotations

from typing import Any

import torch
from torchrl.envs import Compose, RewardScaling, RewardSum, TransformedEnv

from ..envs import CoverageEnv
from ..evaluation import episode_rewards
from ..world import WorldConfig
from .config import RLConfig

REWARD_KEY = ("agents", "reward")
EPISODE_REWARD_KEY = ("agents", "episode_reward")


def iteration_seed(seed: int, i: int) -> int:
    """The seed of iteration ``i`` (env episodes, action sampling, minibatches)."""
    return int(seed) * 1_000_003 + 7919 * int(i) + 1


def make_env(cfg: RLConfig, world: WorldConfig, num_envs: int, seed: int, scale: float) -> Any:
    """``TransformedEnv(CoverageEnv, RewardSum (raw episode reward) + RewardScaling)``."""
    base = CoverageEnv(
        num_envs=num_envs,
        n_robots=cfg.n_robots,
        world=world,
        max_steps=cfg.max_steps,
        reward=cfg.reward,
        covered_once=cfg.covered_once,
        seed=seed,
    )
    return TransformedEnv(
        base,
        Compose(
            RewardSum(in_keys=[REWARD_KEY], out_keys=[EPISODE_REWARD_KEY]),
            RewardScaling(loc=0.0, scale=scale, in_keys=[REWARD_KEY]),
        ),
    )


def reward_scale(cfg: RLConfig, world: WorldConfig) -> float:
    """``ppo.reward_scale``, or ``1 / (n_robots * step)`` by default (O(1) rewards per step)."""
    if cfg.ppo.reward_scale > 0:
        return float(cfg.ppo.reward_scale)
    per_robot = 1 if cfg.reward == "marginal" else cfg.n_robots
    return 1.0 / float(per_robot * world.step)


def team_coverage(episode_reward: torch.Tensor, reward: str) -> torch.Tensor:
    """Team coverage per episode from per-robot episode rewards ``[E, N, 1]``: float ``[E]``."""
    r = episode_reward[..., 0]
    return r[..., 0] if reward == "team" else r.sum(-1)


@torch.no_grad()
def greedy_coverage(
    cfg: RLConfig, world: WorldConfig, policy: Any, episodes: int, seed: int
) -> torch.Tensor:
    """Team coverage per step of ``policy`` on ``episodes`` seeded episodes: float64 ``[E, T]``."""

    return episode_rewards(
        world,
        policy,
        n_robots=cfg.n_robots,
        steps=cfg.max_steps,
        covered_once=cfg.covered_once,
        episodes=episodes,
        seed=seed,
    )

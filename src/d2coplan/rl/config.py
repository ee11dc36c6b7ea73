"""Typed config of ``python -m d2coplan.rl`` (the schema ``rl_schema`` of ``conf/rl.yaml``).

Every key is checked at construction, naming the key, its value and the allowed range, so a
setting that cannot train (a non-finite learning rate, a negative clip norm, a run that never
trains the actor) is refused before any work is done.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..world import WorldConfig
from .actor import ALGORITHMS

INITS = ("imitation", "scratch")
REWARDS = ("team", "marginal")
LOGGERS = ("csv", "tensorboard", "wandb", "none")
SEED_LIMIT = 2**40
"""``|seed| <= SEED_LIMIT`` keeps every per-iteration seed inside torch's range."""


def _int(key: str, value: object, low: int, high: int | None = None, optional: bool = False):
    """Raise naming ``key``, ``value`` and the range unless an int in ``[low, high]`` (or None)."""
    if value is None and optional:
        return
    allowed = f">= {low}" if high is None else f"[{low}, {high}]"
    allowed += " or null" if optional else ""
    if isinstance(value, bool) or not isinstance(value, int):
        raise TypeError(f"{key}={value!r} must be an integer; allowed: {allowed}")
    if value < low or (high is not None and value > high):
        raise ValueError(f"{key}={value} is out of range; allowed: {allowed}")


def _real(key: str, value: object, test, allowed: str) -> None:
    """Raise naming ``key``, ``value`` and ``allowed`` unless a finite number with ``test(v)``."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TypeError(f"{key}={value!r} must be a number; allowed: {allowed}")
    if not (math.isfinite(float(value)) and test(float(value))):
        raise ValueError(f"{key}={value} is out of range; allowed: {allowed}")


def _bool(key: str, value: object) -> None:
    if not isinstance(value, bool):
        raise TypeError(f"{key}={value!r} must be true or false")


def _choice(key: str, value: object, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ValueError(f"{key}={value!r} is unknown; allowed: {list(allowed)}")


@dataclass
class CollectorConfig:
    """TorchRL ``Collector``: ``num_envs`` episodes of ``max_steps`` steps per batch."""

    num_envs: int = 8  # envs stepped in lockstep; a batch is num_envs whole episodes
    iterations: int = 60  # collector batches (PPO iterations)

    def __post_init__(self) -> None:
        for name in ("num_envs", "iterations"):
            _int(f"collector.{name}", getattr(self, name), 1)


@dataclass
class PPOConfig:
    """``ClipPPOLoss`` + ``GAE`` settings and the optimiser."""

    epochs: int = 2  # passes over each batch
    minibatch: int = 40  # frames (env steps, all robots) per gradient step
    clip: float = 0.2  # PPO clip epsilon
    entropy: float = 0.0  # entropy bonus coefficient
    gamma: float = 1.0  # GAE discount (finite episodes: 1 is the episode's coverage)
    lmbda: float = 0.95  # GAE lambda
    lr: float = 1.0e-4  # actor learning rate (small: fine-tuning an imitation planner)
    critic_lr: float = 1.0e-3  # critic learning rate
    max_grad_norm: float = 1.0  # gradient clipping
    critic_warmup: int = 3  # first iterations train the critic only
    reward_scale: float = 0.0  # reward multiplier for the loss (0: 1 / (n_robots * world.step))
    normalize_advantage: bool = True  # ClipPPOLoss normalize_advantage
    kl_weight: float = 0.0  # loss_kl = w * KL(imitation || policy) per robot (0: none)
    bc_weight: float = 0.0  # loss_bc = w * CE(policy, imitation's argmax) per robot (0: none)

    def __post_init__(self) -> None:
        _int("ppo.epochs", self.epochs, 1)
        _int("ppo.minibatch", self.minibatch, 1)
        _real("ppo.clip", self.clip, lambda v: 0 < v < 1, "(0, 1)")
        _real("ppo.entropy", self.entropy, lambda v: v >= 0, "finite and >= 0")
        _real("ppo.gamma", self.gamma, lambda v: 0 < v <= 1, "(0, 1]")
        _real("ppo.lmbda", self.lmbda, lambda v: 0 <= v <= 1, "[0, 1]")
        _real("ppo.lr", self.lr, lambda v: v >= 0, "finite and >= 0")
        _real("ppo.critic_lr", self.critic_lr, lambda v: v > 0, "finite and > 0")
        _real("ppo.max_grad_norm", self.max_grad_norm, lambda v: v > 0, "finite and > 0")
        _int("ppo.critic_warmup", self.critic_warmup, 0)
        _real("ppo.reward_scale", self.reward_scale, lambda v: v >= 0,
              "finite and > 0, or 0 for 1 / (n_robots * world.step)")  # fmt: skip
        _bool("ppo.normalize_advantage", self.normalize_advantage)
        _real("ppo.kl_weight", self.kl_weight, lambda v: v >= 0, "finite and >= 0 (0: no term)")
        _real("ppo.bc_weight", self.bc_weight, lambda v: v >= 0, "finite and >= 0 (0: no term)")


@dataclass
class RLConfig:
    """The top-level config of ``python -m d2coplan.rl`` (``conf/rl.yaml``)."""

    world: WorldConfig = "???"  # the world group (conf/world), typed by world_schema
    algorithm: str = "mappo"  # mappo (centralized critic) | ippo (per-robot critic)
    reward: str = "team"  # team | marginal
    covered_once: bool = True  # a target counts once per episode
    max_steps: int = 20  # T: episode length
    n_robots: int = 20
    init: str = "imitation"  # imitation (from checkpoint) | scratch
    checkpoint: str | None = None  # planner.pt of python -m d2coplan.train, or its run dir
    dmp_checkpoint: str | None = None  # moving targets: dmp.pt (default: the run dir's dmp.pt)
    trusted_modules: list[str] = field(default_factory=list)  # your modules the checkpoint may use
    train_dmp: bool = False  # fine-tune the DMP too (false: its weights stay bit for bit)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    eval_episodes: int = 48  # greedy evaluation episodes at the end (same seeds for every planner)
    eval_every: int = 10  # greedy evaluation on eval_curve_episodes every k iterations (0: never)
    eval_curve_episodes: int = 8
    eval_seed: int = 777  # seed of the evaluation episodes (never used for training)
    logger: str = "csv"  # torchrl logger: csv | tensorboard | wandb | none
    progress: bool = True
    resume: bool = False  # continue from last.pt in the run dir (same seed -> same numbers)
    checkpoint_every: int = 1  # write last.pt every k iterations
    stop_after: int | None = None  # stop after this iteration (to test resume); None = all
    seed: int = 0
    threads: int | None = 2  # torch intra-op threads (None: torch's default)

    def __post_init__(self) -> None:
        _choice("algorithm", self.algorithm, tuple(ALGORITHMS))
        _choice("reward", self.reward, REWARDS)
        _choice("init", self.init, INITS)
        _choice("logger", self.logger, LOGGERS)
        if self.init == "imitation" and not self.checkpoint:
            raise ValueError(
                "init=imitation needs checkpoint=PATH (a planner.pt of python -m d2coplan.train); "
                "or init=scratch"
            )
        if self.init == "scratch" and self.checkpoint:
            raise ValueError(
                f"init=scratch starts from random weights, so checkpoint={self.checkpoint} would be "
                "ignored; allowed: checkpoint=null with init=scratch, or init=imitation"
            )
        anchor = {k: getattr(self.ppo, k) for k in ("kl_weight", "bc_weight")}
        if self.init == "scratch" and any(v > 0 for v in anchor.values()):
            bad = ", ".join(f"ppo.{k}={v}" for k, v in anchor.items() if v > 0)
            raise ValueError(
                f"{bad} pulls the policy towards the imitation planner, but init=scratch has "
                "none; allowed: ppo.kl_weight=0 and ppo.bc_weight=0 with init=scratch, or "
                "init=imitation"
            )
        for key in ("covered_once", "train_dmp", "progress", "resume"):
            _bool(key, getattr(self, key))
        _int("max_steps", self.max_steps, 1)
        _int("n_robots", self.n_robots, 1)
        _int("eval_episodes", self.eval_episodes, 0)  # 0: no final evaluation
        _int("eval_every", self.eval_every, 0)
        _int("eval_curve_episodes", self.eval_curve_episodes, 1)
        _int("eval_seed", self.eval_seed, -SEED_LIMIT, SEED_LIMIT)
        _int("checkpoint_every", self.checkpoint_every, 1)
        _int("stop_after", self.stop_after, 1, optional=True)
        _int("seed", self.seed, -SEED_LIMIT, SEED_LIMIT)
        _int("threads", self.threads, 1, optional=True)
        iters, warm = self.collector.iterations, self.ppo.critic_warmup
        if warm >= iters:
            raise ValueError(
                f"ppo.critic_warmup={warm} with collector.iterations={iters}: the actor would never "
                f"be trained (the RL planner would be the imitation one); allowed: "
                f"ppo.critic_warmup < collector.iterations"
            )

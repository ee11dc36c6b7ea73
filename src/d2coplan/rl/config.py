"""Typed config of ``python -m d2coplan.rl`` (the schema ``rl_schema`` of ``conf/rl.yaml``)."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..world import WorldConfig
from .actor import ALGORITHMS

INITS = ("imitation", "scratch")
REWARDS = ("team", "marginal")


@dataclass
class CollectorConfig:
    """TorchRL ``Collector``: ``num_envs`` episodes of ``max_steps`` steps per batch."""

    num_envs: int = 8  # envs stepped in lockstep; a batch is num_envs whole episodes
    iterations: int = 60  # collector batches (PPO iterations)

    def __post_init__(self) -> None:
        for name in ("num_envs", "iterations"):
            if getattr(self, name) < 1:
                raise ValueError(f"collector.{name}={getattr(self, name)} is out of range; >= 1")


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

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.minibatch < 1:
            raise ValueError("ppo.epochs and ppo.minibatch must be >= 1")
        if not 0 < self.clip < 1:
            raise ValueError(f"ppo.clip={self.clip} is out of range; allowed: (0, 1)")
        if not (0 < self.gamma <= 1 and 0 <= self.lmbda <= 1):
            raise ValueError(f"ppo.gamma={self.gamma}, ppo.lmbda={self.lmbda}: need (0,1], [0,1]")
        if not (self.lr >= 0 and self.critic_lr > 0):
            raise ValueError(f"ppo.lr={self.lr}, ppo.critic_lr={self.critic_lr} must be >= 0, > 0")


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
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm={self.algorithm!r} is unknown; allowed: {ALGORITHMS}")
        if self.reward not in REWARDS:
            raise ValueError(f"reward={self.reward!r} is unknown; allowed: {REWARDS}")
        if self.init not in INITS:
            raise ValueError(f"init={self.init!r} is unknown; allowed: {INITS}")
        if self.init == "imitation" and not self.checkpoint:
            raise ValueError(
                "init=imitation needs checkpoint=PATH (a planner.pt of python -m d2coplan.train); "
                "or init=scratch"
            )
        if self.max_steps < 1 or self.n_robots < 1:
            raise ValueError("max_steps and n_robots must be >= 1")

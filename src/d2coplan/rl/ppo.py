"""Multi-agent PPO fine-tuning of D2CoPlan from TorchRL parts (``python -m d2coplan.rl``).

One iteration: TorchRL's ``Collector`` rolls the ``ProbabilisticActor`` out in a
``TransformedEnv(CoverageEnv, RewardSum + RewardScaling)`` for ``num_envs`` whole episodes
(``reset_at_each_iter``), ``GAE`` computes advantages with the critic, and ``ClipPPOLoss`` (as
:class:`~d2coplan.rl.loss.AnchoredPPOLoss`: with ``ppo.kl_weight`` / ``ppo.bc_weight`` also a
pull towards a frozen copy of the imitation start) is optimised for ``ppo.epochs`` over
minibatches drawn by a ``ReplayBuffer`` with ``SamplerWithoutReplacement``; the first
``ppo.critic_warmup`` iterations train the critic only. Episodes are of fixed length, so the end of an episode is terminal
for GAE (the critic sees the time left).

Determinism and resume: iteration ``i`` reseeds the env and torch's global RNG (sampling,
minibatches) from ``(seed, i)``, and ``last.pt`` (the checksummed checkpoint format) holds the
actor, critic, optimiser and history after every ``checkpoint_every`` iterations, so
``resume=true`` continues with exactly the numbers of an uninterrupted run.

Files in the run dir: ``last.pt`` (kind ``rl_state``), ``rl_planner.pt`` (kind ``rl_planner``:
the fine-tuned network, :func:`load_rl_planner`), ``metrics.json``, ``learning_curve.png``,
``logs/`` (TorchRL logger).
"""

from __future__ import annotations

import dataclasses
import json
import time
import warnings
from pathlib import Path
from typing import Any

import torch

from ..files import atomic_write_text
from ..nn.checkpoint import read_checkpoint, write_checkpoint
from ..paths import CURVE_FILE, LAST_FILE, METRICS_FILE, RL_PLANNER_FILE, RUN_NOTES_FILE, run_notes
from ..pipeline import world_of
from ..progress import progress
from ..regimes.run import load_dmp
from ..run_config import RL_RESUME_MAY_CHANGE, config_diff
from ..training.loggers import LOG_DIR, make_logger
from ..world import WorldConfig
from .actor import (
    GreedyPolicy,
    imitation_net,
    make_actor,
    make_critic,
)
from .checkpoints import imitation_files, load_imitation, save_rl_planner
from .config import RLConfig
from .env import (
    EPISODE_REWARD_KEY,
    REWARD_KEY,
    greedy_coverage,
    iteration_seed,
    make_env,
    reward_scale,
    team_coverage,
)
from .loss import ACTOR_TERMS, LOGGED, frozen_copy, make_loss
from .report import final_evaluation, learning_curve

LAST, PLANNER, METRICS, CURVE = LAST_FILE, RL_PLANNER_FILE, METRICS_FILE, CURVE_FILE


def _expand_done(data: Any) -> None:
    """Per-robot ``("next", "agents", "done"/"terminated")`` from the root ``done`` (fixed-length
    episodes end for good: terminal for GAE)."""
    shape = data.get(("next", *REWARD_KEY)).shape
    done = data.get(("next", "done")).unsqueeze(-1).expand(shape)
    data.set(("next", "agents", "done"), done.clone())
    data.set(("next", "agents", "terminated"), done.clone())


def config_record(cfg: RLConfig, world: WorldConfig) -> dict[str, Any]:
    """The whole config as plain data, kept in ``last.pt`` so that a resume can be compared."""
    d = dataclasses.asdict(cfg) if dataclasses.is_dataclass(cfg) else dict(cfg)
    return {**d, "world": world.to_dict()}


def resume_state(cfg: RLConfig, world: WorldConfig, last: Path) -> dict[str, Any] | None:
    """``last.pt``'s state for ``resume=true`` (``None`` otherwise), refused before any work when
    there is none or when a key outside ``RL_RESUME_MAY_CHANGE`` differs (another ``checkpoint=``,
    ``ppo.lr``, ``seed``...), naming each with both values."""

    if not cfg.resume:
        return None
    if not last.is_file():
        raise FileNotFoundError(
            f"resume=true but {last} does not exist: there is no run to continue; set "
            "hydra.run.dir= to the run to resume, or resume=false to start a new one"
        )
    st = read_checkpoint(last, "rl_state")["state"]
    if "config" in st:  # runs older than issue 24 keep only the context (compared below)
        diff = config_diff(st["config"], config_record(cfg, world), RL_RESUME_MAY_CHANGE)
        if diff:
            raise ValueError(
                f"cannot resume from {last}: the run was made with other settings "
                f"({'; '.join(diff)}). A resume may change only {list(RL_RESUME_MAY_CHANGE)}; "
                "resume with the original settings, or start a new run (another hydra.run.dir)"
            )
    return st


def train_rl(cfg: RLConfig, out_dir: str | Path) -> dict[str, Any]:
    """Run PPO fine-tuning; returns the metrics written to ``metrics.json``."""
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, ReplayBuffer, SamplerWithoutReplacement
    from torchrl.objectives import ValueEstimators

    warnings.filterwarnings("ignore", message="You requested advantage normalization")

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if cfg.threads:
        torch.set_num_threads(int(cfg.threads))
    world = world_of(cfg.world)
    saved = resume_state(cfg, world, out / LAST)  # before any work: refuse an impossible resume
    planner_file, dmp_file = imitation_files(
        cfg.checkpoint if cfg.init == "imitation" else None, cfg.dmp_checkpoint, world
    )
    trusted = tuple(cfg.trusted_modules)
    imit = load_imitation(planner_file, world, trusted) if planner_file is not None else None
    dmp = load_dmp(dmp_file) if dmp_file is not None else None
    net = imitation_net(
        imit, world, cfg.covered_once, seed=cfg.seed, dmp=dmp, train_dmp=cfg.train_dmp
    )
    torch.manual_seed(cfg.seed)
    actor = make_actor(net, cfg.covered_once)
    critic = make_critic(
        world, cfg.n_robots, cfg.max_steps, cfg.covered_once, algorithm=cfg.algorithm
    )
    scale = reward_scale(cfg, world)
    env = make_env(cfg, world, cfg.collector.num_envs, cfg.seed, scale)
    p = cfg.ppo
    # the frozen reference of ppo.kl_weight / bc_weight: the imitation start, before any step
    anchored = p.kl_weight > 0 or p.bc_weight > 0
    reference = frozen_copy(net) if anchored else None
    loss = make_loss(actor, critic, p, reference, cfg.covered_once, net.dmp is not None)
    loss.make_value_estimator(ValueEstimators.GAE, gamma=p.gamma, lmbda=p.lmbda)
    optim = torch.optim.Adam(
        [
            {"params": [q for q in actor.parameters() if q.requires_grad], "lr": p.lr},
            {"params": list(critic.parameters()), "lr": p.critic_lr},
        ]
    )
    frames = cfg.collector.num_envs * cfg.max_steps
    rb = ReplayBuffer(
        storage=LazyTensorStorage(frames),
        sampler=SamplerWithoutReplacement(),
        batch_size=min(p.minibatch, frames),
    )
    history: list[dict[str, float]] = []
    start = 0
    context = {
        "world": world.to_dict(),
        "algorithm": cfg.algorithm,
        "reward": cfg.reward,
        "covered_once": cfg.covered_once,
        "max_steps": cfg.max_steps,
        "n_robots": cfg.n_robots,
        "init": cfg.init,
        "dmp": dmp_file is not None,
        "train_dmp": cfg.train_dmp,
        "seed": cfg.seed,
        "ppo": dataclasses.asdict(p),
        "num_envs": cfg.collector.num_envs,
    }
    last = out / LAST
    if saved is not None:
        st = saved
        if st["context"] != context:
            diff = sorted(k for k in context if st["context"].get(k) != context[k])
            raise ValueError(f"cannot resume from {last}: settings differ ({diff})")
        actor.load_state_dict(st["actor"])
        critic.load_state_dict(st["critic"])
        optim.load_state_dict(st["optimizer"])
        history, start = list(st["history"]), int(st["iteration"])
    logger = make_logger(cfg.logger, out, LOG_DIR)
    curve_policy = GreedyPolicy(net, cfg.covered_once)

    def evaluate_curve(i: int) -> float:
        r = greedy_coverage(cfg, world, curve_policy, cfg.eval_curve_episodes, cfg.eval_seed)
        return float(r.sum(1).mean())

    collector = Collector(
        env,
        actor,
        frames_per_batch=frames,
        total_frames=-1,
        reset_at_each_iter=True,
        auto_register_policy_transforms=False,
    )
    iters = cfg.collector.iterations
    stop = iters if cfg.stop_after is None else min(iters, int(cfg.stop_after))
    bar = progress(total=iters, initial=start, desc="ppo", disable=not cfg.progress, unit="it")
    t0 = time.perf_counter()
    it = iter(collector)
    if start == 0 and cfg.eval_every > 0 and not history:
        history.append({"iteration": 0, "eval_coverage": evaluate_curve(0)})
    for i in range(start, stop):
        s = iteration_seed(cfg.seed, i)
        env.base_env.set_seed(s)
        torch.manual_seed(s)
        data = next(it)
        _expand_done(data)
        with torch.no_grad():
            loss.value_estimator(
                data,
                params=loss.critic_network_params,
                target_params=loss.target_critic_network_params,
            )
        done = data.get(("next", "done"))[..., 0]
        ep_cov = team_coverage(data.get(("next", *EPISODE_REWARD_KEY))[done], cfg.reward)
        rb.empty()
        rb.extend(data.reshape(-1))
        actor_on = i >= p.critic_warmup
        sums: dict[str, float] = {}
        steps = 0
        for _ in range(p.epochs):
            for _ in range(max(1, frames // rb._batch_size)):
                sub = rb.sample()
                lv = loss(sub)
                total = lv["loss_critic"]
                if actor_on:  # the actor's terms: objective, entropy bonus, KL / BC pull
                    for k in ACTOR_TERMS:
                        if k in lv.keys():  # noqa: SIM118 (a TensorDict)
                            total = total + lv[k]
                if not torch.isfinite(total):  # before the step: last.pt keeps finite weights
                    raise FloatingPointError(
                        f"non-finite PPO loss at iteration {i + 1}; training stopped (last.pt "
                        "keeps the last good iteration); lower ppo.lr / ppo.critic_lr"
                    )
                total.backward()
                torch.nn.utils.clip_grad_norm_(loss.parameters(), p.max_grad_norm)
                optim.step()
                optim.zero_grad(set_to_none=True)
                for k in LOGGED:
                    if k in lv.keys():  # noqa: SIM118
                        sums[k] = sums.get(k, 0.0) + float(lv[k].detach())
                steps += 1
        rec = {
            "iteration": i + 1,
            "episode_coverage": float(ep_cov.mean()),
            **{k: v / steps for k, v in sums.items()},
            "actor_trained": float(actor_on),
        }
        if cfg.eval_every > 0 and ((i + 1) % cfg.eval_every == 0 or i + 1 == iters):
            rec["eval_coverage"] = evaluate_curve(i + 1)
        history.append(rec)
        if logger is not None:
            for k, v in rec.items():
                if k != "iteration":
                    logger.log_scalar(k, v, step=i + 1)
        bar.update(1)
        bar.set_postfix(cov=f"{rec['episode_coverage']:.0f}", eval=rec.get("eval_coverage", "-"))
        if (i + 1) % max(1, cfg.checkpoint_every) == 0 or i + 1 == stop:
            state = {
                "actor": actor.state_dict(),
                "critic": critic.state_dict(),
                "optimizer": optim.state_dict(),
                "iteration": i + 1,
                "history": history,
                "context": context,
                "config": config_record(cfg, world),
            }
            write_checkpoint(last, "rl_state", state, extra={"iteration": i + 1})
    bar.close()
    collector.shutdown()
    wall = time.perf_counter() - t0
    extra = {"world": world.to_dict(), "init": cfg.init, "covered_once": cfg.covered_once}
    save_rl_planner(out / PLANNER, net, extra)
    metrics: dict[str, Any] = {
        "iterations_done": stop,
        "train_wall_s": wall,
        "frames_per_iteration": frames,
        "history": history,
        "config": dataclasses.asdict(cfg) if dataclasses.is_dataclass(cfg) else {},
    }
    if stop == iters and cfg.eval_episodes > 0:
        metrics["evaluation"] = final_evaluation(cfg, world, net, imit, dmp)
    metrics["wall_s"] = time.perf_counter() - t0
    atomic_write_text(json.dumps(metrics, indent=2, default=str) + "\n", out / METRICS)

    learning_curve(out / CURVE, history, metrics.get("evaluation"))
    atomic_write_text(run_notes(out), out / RUN_NOTES_FILE)  # after every file it names
    return metrics

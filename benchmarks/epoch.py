"""Where one epoch of ``python -m d2coplan.train`` goes, and the validation pass kept across epochs.

    python benchmarks/epoch.py [--val-scenes 1600] [--repeat 3] [--threads 2]

Builds the default recipe's network and world, then times, in this process, each part of an epoch:
the fresh Expert-labelled scenes, the DAgger rollouts and their labels, the training steps, and the
validation pass two ways. The baseline rebuilds the validation batches every epoch and computes
the stateless counts and overlaps every time. The kept pass builds the batches once, with
``D2CoPlan.fixed_inputs``, and reuses them every epoch (``pipeline.planner.scored_every_epoch``,
what the trainer does now). It prints seconds per part, the kept/rebuilt ratio, and checks that
both passes give the same validation loss bit for bit.
"""

from __future__ import annotations

import argparse
import time

import torch
from hydra import compose, initialize_config_dir

from d2coplan.configs import config_dir, register_configs
from d2coplan.data import generate, labelled_states, rollout_policy, rollout_states
from d2coplan.nn import deterministic_kernels, flush_denormals, keep_freed_memory
from d2coplan.pipeline.planner import build_model, scored_every_epoch, world_of
from d2coplan.seeds import stream_generator
from d2coplan.training import planner_loss


def best_of(fn, repeat: int) -> float:
    """Best-of-``repeat`` seconds of ``fn()``."""
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def main() -> None:
    """Print the epoch's parts and the validation ratio."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--val-scenes", type=int, default=1600)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    deterministic_kernels(), flush_denormals(), keep_freed_memory()  # as python -m d2coplan.train
    register_configs()
    with initialize_config_dir(str(config_dir()), version_base="1.3"):
        cfg = compose("config")
    world, data, train = world_of(cfg.world), cfg.data, cfg.train
    torch.manual_seed(0)
    model = build_model(cfg.planner, world)
    half, n, bs = int(data.fresh_per_epoch) // 2, int(data.n_robots), int(train.batch_size)

    def fresh():
        return generate(world, half, n, seed=0, chunk=int(data.chunk), progress=False,
                        purpose="fresh_data", first_chunk=7, gains=True)  # fmt: skip

    def rollouts():
        gen = stream_generator("dagger", 0, 7)
        policy = rollout_policy("planner", world, model.eval(), "cpu")
        return rollout_states(world, policy, half, n, int(data.rollout_steps), gen), gen

    fresh_ds = fresh()
    states, gen = rollouts()
    epoch_ds = fresh_ds.concat(labelled_states(world, states, True, 0, 0, gen))
    val = generate(world, args.val_scenes, n, seed=1, chunk=int(data.chunk), progress=False,
                   purpose="fresh_data", first_chunk=3, gains=True)  # fmt: skip
    loss_fn = planner_loss(model, train)
    opt = torch.optim.Adam(model.parameters(), lr=1e-6)

    def train_steps():
        model.train()
        for b in epoch_ds.batches(torch.arange(len(epoch_ds)), bs):
            opt.zero_grad()
            loss_fn(b)[0].backward()
            opt.step()

    def validate(batches) -> float:
        model.eval()
        with torch.no_grad():
            return sum(float(loss_fn(b)[0]) for b in batches())

    rebuilt = lambda: val.batches(torch.arange(len(val)), bs)  # noqa: E731
    kept = scored_every_epoch(model, rebuilt)
    kept()  # built once, before the epochs
    parts = {
        "fresh scenes + Expert labels": best_of(fresh, args.repeat),
        "DAgger rollouts": best_of(rollouts, args.repeat),
        "their Expert labels": best_of(
            lambda: labelled_states(world, states, True, 0, 0, gen), args.repeat
        ),  # fmt: skip
        "training steps": best_of(train_steps, args.repeat),
    }
    t_rebuilt = best_of(lambda: validate(rebuilt), args.repeat)
    t_kept = best_of(lambda: validate(kept), args.repeat)
    same = validate(rebuilt) == validate(kept)
    print(f"default recipe, {torch.get_num_threads()} threads, {args.val_scenes} validation scenes")
    for name, s in parts.items():
        print(f"  {name:32s} {s:6.2f} s")
    print(f"  {'validation, rebuilt (baseline)':32s} {t_rebuilt:6.2f} s")
    print(f"  {'validation, kept (now)':32s} {t_kept:6.2f} s")
    epoch_before = sum(parts.values()) + t_rebuilt
    print(f"validation kept / rebuilt: {t_kept / t_rebuilt:.2f}x the time; the epoch "
          f"{(epoch_before - t_rebuilt + t_kept) / epoch_before:.2f}x; same loss bit for bit: {same}")  # fmt: skip


if __name__ == "__main__":
    main()

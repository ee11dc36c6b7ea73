"""Epochs with the next epoch's fresh scenes labelled ahead in a worker process, against in line.

    python benchmarks/fresh_ahead.py [--epochs 4] [--rollout-fraction 0.0] [--threads 2]
        [--worker-threads 1] [--nice 10]

Builds the default recipe's network and world and trains it, in this process, for ``--epochs``
epochs of ``fresh_batches`` with ``data.prefetch=false`` (the baseline: each epoch labels its scenes
when it starts) and as many with ``data.prefetch=true`` (a worker process labels the next epoch's
while this one trains), alternating, from the same weights and shuffle generator. It prints the
mean seconds per epoch (the first epoch of each run, which nothing labels ahead, left out), the
ratio, and whether both runs saw the same batches and reached the same weights bit for bit.
``--rollout-fraction 0`` is the design card's static planner (2 000 fresh scenes an epoch), the
default 0.5 ``python -m d2coplan.train`` (1 000 fresh scenes, 1 000 DAgger states).
"""

from __future__ import annotations

import argparse
import copy
import time

import torch
from hydra import compose, initialize_config_dir

from d2coplan.configs import config_dir, register_configs
from d2coplan.nn import deterministic_kernels, flush_denormals, keep_freed_memory
from d2coplan.pipeline import ahead as ahead_mod
from d2coplan.pipeline import fresh_batches
from d2coplan.pipeline.planner import build_model, world_of
from d2coplan.training import planner_loss


def main() -> None:
    """Print seconds per epoch in line and ahead, their ratio, and the bit-for-bit checks."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--epochs", type=int, default=4)
    p.add_argument("--rollout-fraction", type=float, default=None)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--worker-threads", type=int, default=ahead_mod.THREADS)
    p.add_argument("--nice", type=int, default=ahead_mod.NICE)
    args = p.parse_args()
    ahead_mod.THREADS, ahead_mod.NICE = args.worker_threads, args.nice
    torch.set_num_threads(args.threads)
    deterministic_kernels(), flush_denormals(), keep_freed_memory()  # as python -m d2coplan.train
    register_configs()
    over = (
        [] if args.rollout_fraction is None else [f"data.rollout_fraction={args.rollout_fraction}"]
    )
    with initialize_config_dir(str(config_dir()), version_base="1.3"):
        cfg = compose("config", overrides=over)
    world, train = world_of(cfg.world), cfg.train
    torch.manual_seed(0)
    start = build_model(cfg.planner, world)
    runs, rng = {}, torch.get_rng_state()
    for prefetch in (False, True):
        model = copy.deepcopy(start)
        data = copy.deepcopy(cfg.data)
        data.prefetch = prefetch
        source = fresh_batches(world, data, int(train.batch_size), gains=True, model=model)
        loss_fn = planner_loss(model, train)
        opt = torch.optim.Adam(model.parameters(), lr=1e-4)
        g = torch.Generator().manual_seed(0)
        runs[prefetch] = {"model": model, "source": source, "loss": loss_fn, "opt": opt, "g": g,
                          "times": [], "ys": [], "rng": rng}  # fmt: skip

    def epoch(run: dict) -> None:
        torch.set_rng_state(run["rng"])  # each run its own dropout stream
        t = time.perf_counter()
        run["model"].train()
        for b in run["source"](run["g"]):
            run["opt"].zero_grad()
            run["loss"](b)[0].backward()
            run["opt"].step()
            run["ys"].append(b.y)
        run["times"].append(time.perf_counter() - t)
        run["rng"] = torch.get_rng_state()

    try:
        for _ in range(args.epochs):
            for prefetch in (False, True):
                epoch(runs[prefetch])
    finally:
        runs[True]["source"].close()
    line, ahead = (sum(runs[k]["times"][1:]) / max(1, args.epochs - 1) for k in (False, True))
    same_batches = all(
        torch.equal(a, b) for a, b in zip(runs[False]["ys"], runs[True]["ys"], strict=True)
    )
    same_weights = all(
        torch.equal(a, b)
        for a, b in zip(
            runs[False]["model"].state_dict().values(),
            runs[True]["model"].state_dict().values(),
            strict=True,
        )
    )
    frac = float(cfg.data.rollout_fraction)
    print(f"fresh_per_epoch {cfg.data.fresh_per_epoch}, rollout_fraction {frac}, "
          f"{torch.get_num_threads()} threads, worker {args.worker_threads} thread(s) at nice "
          f"+{args.nice}, {args.epochs} epochs each (first left out)")  # fmt: skip
    print(f"  in line (baseline)  {line:6.2f} s per epoch  {runs[False]['times']}")
    print(f"  labelled ahead      {ahead:6.2f} s per epoch  {runs[True]['times']}")
    print(f"ahead / in line: {ahead / line:.2f}x the time; same batches: {same_batches}; "
          f"same weights bit for bit: {same_weights}; jobs used: {runs[True]['source'].ahead.used}")  # fmt: skip


if __name__ == "__main__":
    main()

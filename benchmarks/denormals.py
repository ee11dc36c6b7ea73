"""Subnormal weights and CPU speed: the default recipe's training step with and without flushing
subnormal floats to zero (``d2coplan.nn.flush_denormals``), in the same process.

    PYTHONPATH=src python benchmarks/denormals.py [--epochs 20] [--threads 1]

Trains the default recipe's network (count encoder, GreedyConv [256, 128], regret loss, batch 16)
on fresh Expert-labelled scenes without flushing, printing each epoch's time (weight decay pushes
unused weights towards zero and they turn subnormal), counts the subnormal weights at the end, then
times forward + backward of one batch on those weights with the flush off and on (best of 3 rounds
of 20 steps each) and prints the ratio.
"""

from __future__ import annotations

import argparse
import functools
import time

import torch

from d2coplan.data.dataset import generate
from d2coplan.nn import D2CoPlan, flush_denormals, keep_freed_memory
from d2coplan.nn.counts import CountEncoder, PairOverlaps
from d2coplan.nn.greedy_conv import GreedyConv
from d2coplan.training import TrainConfig, fit, regret_loss
from d2coplan.world import WorldConfig


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--epochs", type=int, default=20)
    ap.add_argument("--scenes", type=int, default=2000, help="fresh scenes per epoch")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    keep_freed_memory()
    torch.set_num_threads(args.threads)
    flush_denormals(False)
    world = WorldConfig()
    torch.manual_seed(0)
    model = D2CoPlan(
        grid=world.grid,
        gnn_features=[256, 128],
        encoder=functools.partial(CountEncoder),
        edges=functools.partial(PairOverlaps),
        layer=functools.partial(GreedyConv, edge_dim=28, hidden=128),
    )
    val = generate(world, 200, 20, seed=0, chunk=200, progress=False, gains=True)

    def train_batches(g: torch.Generator):
        block = int(torch.randint(0, 1 << 16, (1,), generator=g))
        ds = generate(world, args.scenes, 20, seed=0, chunk=2000, progress=False,
                      purpose="fresh_data", first_chunk=block, gains=True)  # fmt: skip
        return ds.batches(torch.arange(len(ds)), 16, shuffle=True, generator=g)

    opts = TrainConfig(epochs=args.epochs, logger="none", progress=False, loss="regret")
    times: list[float] = []
    fit(model, regret_loss(model), train_batches, lambda: val.batches(torch.arange(200), 64), opts,
        None, seed=0, callbacks=[lambda e, r: times.append(r["epoch_s"])])  # fmt: skip
    print("epoch s (flush off):", " ".join(f"{t:.2f}" for t in times))
    tiny = torch.finfo(torch.float32).tiny
    sub = sum(int(((p.abs() < tiny) & (p != 0)).sum()) for p in model.parameters())
    total = sum(p.numel() for p in model.parameters())
    print(
        f"subnormal weights after {args.epochs} epochs: {sub} of {total} ({100 * sub / total:.2f} %)"
    )
    batch, loss = val.batch(torch.arange(16)), regret_loss(model.train())

    def step() -> None:
        model.zero_grad()
        loss(batch)[0].backward()

    best = {}
    for flush in (False, True) * 3:
        flush_denormals(flush)
        step()
        t = time.perf_counter()
        for _ in range(20):
            step()
        ms = (time.perf_counter() - t) / 20 * 1000
        best[flush] = min(best.get(flush, ms), ms)
    flush_denormals(False)
    print(f"step on the trained weights: flush off {best[False]:.2f} ms, on {best[True]:.2f} ms, "
          f"off / on = {best[False] / best[True]:.2f}x")  # fmt: skip


if __name__ == "__main__":
    main()

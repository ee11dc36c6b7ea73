"""Robot-samples/s of one Adam step (64 scenes x 20 robots, 100x100 maps) on this machine.

(a) a straightforward port (nn.Sequential NCHW conv stack + dense graph filter) is the baseline;
(b) D2CoPlan with the paper's full-map encoder; (c) the egocentric-crop encoder. All run on the same
batch in this process. The baseline runs first with the default allocator, then every variant runs
after ``keep_freed_memory()``, so the allocator's share of the speed-up is visible.

    python benchmarks/train_step.py [--steps 3] [--scenes 64] [--robots 20] [--threads 0]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import nn

from d2coplan.batch import scenes_to_batch
from d2coplan.nn import D2CoPlan
from d2coplan.nn.perf import keep_freed_memory
from d2coplan.world import N_ACTIONS, WorldConfig, sample_scenes, shift_operator


class NaivePort(nn.Module):
    """The paper's network written the obvious way: NCHW convs, dense S^k x H_k, linear head."""

    def __init__(self, grid: int = 100, taps: int = 2) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        chans, side = (1, 4, 8, 16), grid
        for i in range(3):
            layers += [nn.Conv2d(chans[i], chans[i + 1], 3), nn.ReLU(), nn.MaxPool2d(2)]
            layers.append(nn.Dropout(0.2))
            side = (side - 2) // 2
        self.cnn = nn.Sequential(*layers, nn.Flatten())
        sizes = (16 * side * side, 512, 128)
        self.h = nn.ParameterList(
            nn.Parameter(nn.init.xavier_normal_(torch.empty(taps, sizes[i], sizes[i + 1])))
            for i in range(2)
        )
        self.b = nn.ParameterList(nn.Parameter(torch.zeros(s)) for s in sizes[1:])
        self.head = nn.Linear(128, N_ACTIONS)

    def forward(self, x: torch.Tensor, shift: torch.Tensor) -> torch.Tensor:
        b, n = shift.shape[:2]
        h = self.cnn(x).view(b, n, -1)
        for weights, bias in zip(self.h, self.b, strict=True):
            out, sx = 0, h
            for k in range(weights.shape[0]):
                sx = sx if k == 0 else shift @ sx
                out = out + sx @ weights[k]
            h = F.relu(out + bias)
        return self.head(F.dropout(h, 0.2, self.training)).view(b * n, -1)


def time_rounds(steps: list[Callable[[], None]], rounds: int) -> list[float]:
    """Best seconds per call of each step, timed round-robin after one warm-up call each.

    Round-robin and best-of keep the ratios honest on a CPU shared with other jobs.
    """
    for step in steps:
        step()
    times: list[list[float]] = [[] for _ in steps]
    for _ in range(rounds):
        for i, step in enumerate(steps):
            t = time.perf_counter()
            step()
            times[i].append(time.perf_counter() - t)
    return [min(t) for t in times]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--steps", type=int, default=3, help="timed Adam steps per variant (best is kept)"
    )
    parser.add_argument("--scenes", type=int, default=64)
    parser.add_argument("--robots", type=int, default=20)
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: default)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    config = WorldConfig()
    scenes = sample_scenes(config, args.scenes, args.robots, torch.Generator().manual_seed(0))
    labels = torch.randint(0, N_ACTIONS, (args.scenes, args.robots))
    batch = scenes_to_batch(config, scenes, labels)
    shift = shift_operator(config, scenes.robots)
    n = batch.num_nodes

    def adam_step(model: nn.Module, forward: Callable[[], torch.Tensor]) -> Callable[[], None]:
        opt = torch.optim.Adam(model.parameters(), lr=5e-3, weight_decay=1e-5)
        model.train()

        def step() -> None:
            opt.zero_grad(set_to_none=True)
            F.cross_entropy(forward(), batch.y).backward()
            opt.step()

        return step

    naive = NaivePort(config.grid)
    naive_step = adam_step(naive, lambda: naive(batch.x, shift))
    print(f"threads={torch.get_num_threads()} batch={args.scenes}x{args.robots} grid={config.grid}")
    (base,) = time_rounds([naive_step], args.steps)
    rows = [("(a) straightforward port, default allocator", base)]
    applied = keep_freed_memory()
    variants: list[tuple[str, Callable[[], None]]] = [
        ("(a) straightforward port, keep_freed_memory", naive_step)
    ]
    for label, kwargs in [
        ("(b) D2CoPlan encoder=full", {}),
        ("(b) D2CoPlan encoder=full, sparse_first_conv=False", {"sparse_first_conv": False}),
        ("(c) D2CoPlan encoder=crop", {"encoder": "crop"}),
    ]:
        model = D2CoPlan(grid=config.grid, **kwargs)
        variants.append((label, adam_step(model, lambda m=model: m(batch))))
    best = time_rounds([step for _, step in variants], args.steps)
    rows += [(label, sec) for (label, _), sec in zip(variants, best, strict=True)]
    print(f"keep_freed_memory applied: {applied}")
    for label, sec in rows:
        print(
            f"{label:<52s} {sec:6.3f} s/step (best) {n / sec:8.0f} robot-samples/s  x{base / sec:5.2f}"
        )


if __name__ == "__main__":
    main()

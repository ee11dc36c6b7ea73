"""Labelling throughput: batched Expert and DG against the loop reference, on the same scenes.

    python benchmarks/expert.py [--scenes 2000] [--ref-scenes 20]

Prints scenes/s for N in {4, 20, 50} and the ratio of the batched planners to the loop reference
(which runs on the first ``--ref-scenes`` of the same scenes), then the end-to-end rate of
``d2coplan.data.generate`` (sampling + Expert labels) at N = 20 against the 2 000 scenes/s target.
"""

from __future__ import annotations

import argparse
import time

import torch

from d2coplan.data import generate
from d2coplan.planners import DecentralizedGreedy, Expert
from d2coplan.planners.reference import dg_ref, expert_ref
from d2coplan.world import WorldConfig, sample_scenes


def rate(fn, n_scenes: int, repeat: int = 1) -> float:
    """Best-of-``repeat`` scenes per second of ``fn()``."""
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return n_scenes / best


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--scenes", type=int, default=2000)
    ap.add_argument("--ref-scenes", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    cfg = WorldConfig()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, grid {cfg.grid}")
    print(
        f"{'N':>3} {'expert/s':>10} {'dg/s':>9} {'ref expert/s':>13} {'ref dg/s':>9} {'expert x':>9} {'dg x':>7}"
    )
    for n in (4, 20, 50):
        s = sample_scenes(cfg, args.scenes, n, torch.Generator().manual_seed(n))
        sub = s[: args.ref_scenes]
        expert, dg = Expert(cfg), DecentralizedGreedy(cfg)
        expert(s[:50])  # warm-up
        e = rate(lambda s=s, f=expert: f(s), args.scenes, args.repeat)
        d = rate(lambda s=s, f=dg: f(s), args.scenes, args.repeat)
        re = rate(lambda sub=sub: expert_ref(cfg, sub), args.ref_scenes)
        rd = rate(lambda sub=sub: dg_ref(cfg, sub), args.ref_scenes)
        assert torch.equal(expert(sub), expert_ref(cfg, sub)), (
            "batched Expert differs from reference"
        )
        print(f"{n:>3} {e:>10.0f} {d:>9.0f} {re:>13.1f} {rd:>9.1f} {e / re:>8.0f}x {d / rd:>6.0f}x")
    n_e2e = max(args.scenes, 4000)
    e2e = rate(lambda: generate(cfg, n_e2e, 20, seed=0, progress=False), n_e2e, args.repeat)
    verdict = "meets" if e2e >= 2000 else "below"
    print(
        f"end-to-end generation + Expert labels, N=20: {e2e:.0f} scenes/s ({verdict} the 2000/s target)"
    )


if __name__ == "__main__":
    main()

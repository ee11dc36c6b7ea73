"""One-scene team-call latency of D2CoPlan variants, one thread, all timed in this process.

A team call is ``LearnedPlanner(scene)``: local maps + graph + forward + argmax, as the scaling
experiment times it. Variants are timed round-robin (median of ``--trials`` calls each) so that a
shared CPU slows them alike.

    PYTHONPATH=src python benchmarks/latency.py --robots 50 --trials 20
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from d2coplan.planners.learned import LearnedPlanner
from d2coplan.world import WorldConfig, sample_scenes
from levers import build, parser  # benchmarks/ is on sys.path when run as a script


def variants() -> dict[str, list[str]]:
    """Name -> levers.py arguments of each timed variant."""
    return {
        "crop (today's default)": ["--encoder", "crop", "--layer", "gf"],
        "full (paper)": ["--encoder", "full", "--layer", "gf"],
        "counts + OffsetConv(overlaps) 512,128": [
            "--encoder", "counts", "--layer", "offset", "--edges", "overlap",
        ],
        "counts + OffsetConv(overlaps) 256,128": [
            "--encoder", "counts", "--layer", "offset", "--edges", "overlap",
            "--features", "256,128",
        ],
        "counts + GreedyConv(overlaps) 256,128 h128": [
            "--encoder", "counts", "--layer", "greedy", "--edges", "overlap",
            "--features", "256,128", "--hidden", "128",
        ],
        "counts+cnn + OffsetConv(overlaps)": [
            "--encoder", "counts+cnn", "--layer", "offset", "--edges", "overlap",
        ],
    }  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robots", type=int, default=50)
    p.add_argument("--trials", type=int, default=20)
    p.add_argument("--repeat", type=int, default=1, help="timed passes over the scenes")
    p.add_argument("--only", default="", help="comma-separated substrings of variant names")
    args = p.parse_args()
    torch.set_num_threads(1)
    world = WorldConfig()
    scenes = sample_scenes(world, args.trials, args.robots, torch.Generator().manual_seed(7))
    planners = {}
    wanted = [w for w in args.only.split(",") if w]
    for name, argv in variants().items():
        if wanted and not any(w in name for w in wanted):
            continue
        torch.manual_seed(0)
        model = build(parser().parse_args(["--name", name, *argv]), world)
        planners[name] = LearnedPlanner(model, world)
        planners[name](scenes[0:1])  # warm-up
    times: dict[str, list[float]] = {k: [] for k in planners}
    for i in [i for _ in range(args.repeat) for i in range(args.trials)]:
        for name, planner in planners.items():
            t = time.perf_counter()
            planner(scenes[i : i + 1])
            times[name].append(time.perf_counter() - t)
    n_calls = args.trials * args.repeat
    print(f"N = {args.robots}, one scene, {torch.get_num_threads()} thread, {n_calls} calls each")
    print("| variant | median ms | lower quartile ms | min ms |")
    print("|---|---|---|---|")
    for name, t in times.items():
        q1 = statistics.quantiles(t, n=4)[0]
        print(
            f"| {name} | {1e3 * statistics.median(t):.2f} | {1e3 * q1:.2f} | {1e3 * min(t):.2f} |"
        )


if __name__ == "__main__":
    main()

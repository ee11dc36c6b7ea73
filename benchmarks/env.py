"""CoverageEnv throughput: today's full-map observations against the egocentric windows.

    python benchmarks/env.py [--envs 16] [--robots 20] [--steps 100] [--repeat 3] [--threads 2]

Paper world, random policy (:class:`~d2coplan.envs.RandomPolicy`), team reward; both options run
in this one process on the same seeds. Prints, per option, env steps/s (``num_envs`` x step calls
per second, best of ``--repeat`` rollouts of ``--steps`` steps with auto-reset) and the bytes of one
frame (observation + ``next``, privileged keys, action, reward and flags included), then the
window/map ratios against the targets (>= 3x the steps/s, <= 1/8 of the bytes). The two options
alternate within each repeat so that both see the same machine load; the load average is printed.
"""

from __future__ import annotations

import argparse
import os
import time

import torch
from tensordict import TensorDictBase

from d2coplan.envs import CoverageEnv, RandomPolicy
from d2coplan.world import WorldConfig


def frame_bytes(rollout: TensorDictBase) -> float:
    """Bytes of every tensor of a rollout ``[B, T]`` divided by its ``B * T`` frames."""
    total = sum(t.numel() * t.element_size() for t in rollout.values(True, True))
    return total / rollout.batch_size.numel()


def make_env(obs: str, args: argparse.Namespace) -> CoverageEnv:
    """The benchmarked env: paper world, team reward, 20-step episodes with auto-reset."""
    return CoverageEnv(
        num_envs=args.envs,
        n_robots=args.robots,
        world=WorldConfig(),
        max_steps=20,
        reward="team",
        seed=0,
        obs=obs,
    )


def timed_rollout(env: CoverageEnv, steps: int) -> tuple[float, TensorDictBase]:
    """Seconds of one ``env.rollout(steps)`` under the random policy, and the rollout."""
    policy = RandomPolicy(seed=0)
    t0 = time.perf_counter()
    r = env.rollout(steps, policy, break_when_any_done=False)
    return time.perf_counter() - t0, r


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--envs", type=int, default=16)
    ap.add_argument("--robots", type=int, default=20)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads, {os.cpu_count()} cores, "
        f"load average {load:.1f}; paper world, {args.robots} robots, {args.envs} envs, "
        f"random policy, team reward"
    )
    print(f"{'obs':>7} {'env steps/s':>12} {'KB/frame':>10}")
    envs = {obs: make_env(obs, args) for obs in ("map", "window")}
    best = dict.fromkeys(envs, float("inf"))
    nbytes = {}
    for env in envs.values():
        timed_rollout(env, 3)  # warm-up
    for _ in range(args.repeat):  # interleaved, so both options see the same load
        for obs, env in envs.items():
            dt, r = timed_rollout(env, args.steps)
            best[obs] = min(best[obs], dt)
            nbytes[obs] = frame_bytes(r)
    res = {obs: (args.envs * args.steps / best[obs], nbytes[obs]) for obs in envs}
    for obs, (rate, size) in res.items():
        print(f"{obs:>7} {rate:>12.0f} {size / 1e3:>10.1f}")
    speed = res["window"][0] / res["map"][0]
    shrink = res["map"][1] / res["window"][1]
    print(
        f"window vs map: {speed:.2f}x steps/s (target >= 3x: {'met' if speed >= 3 else 'missed'}), "
        f"frame 1/{shrink:.1f} of the bytes (target <= 1/8: {'met' if shrink >= 8 else 'missed'})"
    )
    end = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"load average at the end {end:.1f}")


if __name__ == "__main__":
    main()

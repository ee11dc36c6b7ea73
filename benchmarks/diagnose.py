"""Where a trained planner loses to DG: accuracy and coverage/Expert by team size, isolated robots apart.

Loads a checkpoint (``levers.py --save``), draws fresh scenes at each ``--robots`` (seed 99, never
seen in training) and prints, for D2CoPlan, DG and each robot's own argmax over its five footprint
counts (no communication): coverage/Expert and accuracy vs the Expert, overall and on robots with
no communication neighbour.

    PYTHONPATH=src python benchmarks/diagnose.py CKPT --robots 4,20,50 --scenes 500

``--paired`` also scores the default test split (1 600 scenes, as ``levers.py``) and prints the
paired bootstrap 95 % interval of mean (D2CoPlan - DG) coverage/Expert over those scenes.
"""

from __future__ import annotations

import argparse

import torch

from d2coplan.planners import DecentralizedGreedy, Expert
from d2coplan.planners.learned import LearnedPlanner
from d2coplan.world import adjacency, coverage, footprints, sample_scenes


def own_argmax(world, scenes) -> torch.Tensor:
    """Each robot's argmax over its five footprint counts (first index on ties): long ``[B, N]``."""
    fp = footprints(world, scenes)
    s = torch.nn.functional.pad(scenes.targets.int().cumsum(1).cumsum(2), (1, 0, 1, 0))
    bi = torch.arange(fp.shape[0])[:, None, None]
    r0, r1, c0, c1 = fp.unbind(-1)
    cnt = s[bi, r1 + 1, c1 + 1] - s[bi, r0, c1 + 1] - s[bi, r1 + 1, c0] + s[bi, r0, c0]
    return cnt.argmax(-1)


def paired_bootstrap(diff: torch.Tensor, n_boot: int = 10000, seed: int = 0) -> tuple[float, float]:
    """95 % percentile interval of the mean of per-scene differences ``diff [S]``."""
    g = torch.Generator().manual_seed(seed)
    idx = torch.randint(0, len(diff), (n_boot, len(diff)), generator=g)
    means = diff[idx].mean(1)
    return float(means.quantile(0.025)), float(means.quantile(0.975))


def paired_default_test(planner: LearnedPlanner) -> None:
    """D2CoPlan vs DG coverage/Expert on the default test split, with a paired bootstrap CI."""
    from d2coplan.data import load_or_generate
    from levers import CACHE  # benchmarks/ is on sys.path when run as a script

    world = planner.world_config
    ds, _, _ = load_or_generate(
        world, 8000, 20, seed=0, cache_dir=CACHE, chunk=2000, progress=False
    )
    idx = ds.split("test")
    scenes, expert = ds.scenes(idx), ds.actions(idx)
    ref = coverage(world, scenes, expert).double().clamp_min(1)
    ours = torch.cat([planner(scenes[i : i + 200]) for i in range(0, len(idx), 200)])
    r_ours = coverage(world, scenes, ours).double() / ref
    r_dg = coverage(world, scenes, DecentralizedGreedy(world)(scenes)).double() / ref
    lo, hi = paired_bootstrap(r_ours - r_dg)
    print(
        f"default test split ({len(idx)} scenes): D2CoPlan {float(r_ours.mean()):.4f}, DG "
        f"{float(r_dg.mean()):.4f}, D2CoPlan - DG {float((r_ours - r_dg).mean()):+.4f} "
        f"(paired bootstrap 95 % [{lo:+.4f}, {hi:+.4f}]), accuracy "
        f"{float((ours == expert).float().mean()):.4f}"
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("checkpoint")
    p.add_argument("--robots", default="4,20,50")
    p.add_argument("--scenes", type=int, default=500)
    p.add_argument("--paired", action="store_true")
    args = p.parse_args()
    torch.set_num_threads(1)
    planner = LearnedPlanner.from_checkpoint(args.checkpoint)
    world = planner.world_config
    if args.paired:
        paired_default_test(planner)
    print("| N | planner | coverage/Expert | accuracy | accuracy isolated | isolated % |")
    print("|---|---|---|---|---|---|")
    for n in (int(v) for v in args.robots.split(",")):
        scenes = sample_scenes(world, args.scenes, n, torch.Generator().manual_seed(99))
        expert = Expert(world)(scenes)
        iso = ~adjacency(world, scenes.robots).any(-1)
        ref = coverage(world, scenes, expert).double().clamp_min(1)
        acts = {
            "D2CoPlan": torch.cat(
                [planner(scenes[i : i + 100]) for i in range(0, args.scenes, 100)]
            ),
            "DG": DecentralizedGreedy(world)(scenes),
            "own argmax": own_argmax(world, scenes),
        }
        for name, a in acts.items():
            ratio = float((coverage(world, scenes, a).double() / ref).mean())
            acc = float((a == expert).float().mean())
            acc_iso = float((a == expert)[iso].float().mean()) if bool(iso.any()) else float("nan")
            print(
                f"| {n} | {name} | {ratio:.4f} | {acc:.4f} | {acc_iso:.4f} | "
                f"{100 * float(iso.float().mean()):.1f} |"
            )


if __name__ == "__main__":
    main()

"""The DMP -> D2CoPlan chain over whole episodes: one planner, several DMPs, against DG.

    python benchmarks/chain_levers.py RUN/planner.pt DMP_A.pt [DMP_B.pt ...]
        [--settings "5,5,1;10,3,1;20,20,0"] [--episodes 64] [--seed 777] [--json out.json]

Each setting is ``robots,steps,covered_once`` on moving targets, in the planner's own world (its
checkpoint's). Every policy drives the same seeded episodes: DG and the Expert (per step), the
planner on the current windows (``current``), and per DMP the chain (:func:`chain_map` in front of
the planner, as ``experiment=closed_loop`` runs it with ``evaluate.dmp_checkpoint``) and DG on that
DMP's belief (at the ``dg_threshold`` its regime run chose, else 0.5). Each line gives coverage in %
of the per-step Expert and the chain's paired 95 % intervals against DG, ``current``, its own
``dmp_dg`` and the first DMP's chain, in points of the Expert.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import torch

from d2coplan.evaluation import baseline_policies
from d2coplan.evaluation import closed_loop as cl
from d2coplan.evaluation.scoring import format_interval, paired_bootstrap
from d2coplan.experiments.closed_loop import imitation_policy, run_dg_threshold
from d2coplan.planners import make_planner, read_planner
from d2coplan.regimes.run import load_dmp
from d2coplan.rl.belief import BeliefPolicy


def settings(text: str) -> list[tuple[int, int, bool]]:
    """``"5,5,1;20,20,0"`` -> ``[(5, 5, True), (20, 20, False)]`` (robots, steps, covered_once)."""
    out = []
    for part in text.split(";"):
        n, t, c = (int(x) for x in part.split(","))
        if n < 1 or t < 1 or c not in (0, 1):
            raise ValueError(
                f"--settings entry {part!r}: robots >= 1, steps >= 1, covered_once 0|1"
            )
        out.append((n, t, bool(c)))
    return out


def main(argv: list[str]) -> list[dict]:
    """Score every DMP's chain on every setting; print and return one record per setting."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("planner", type=Path)
    ap.add_argument("dmps", nargs="+", type=Path)
    ap.add_argument("--settings", type=settings, default=settings("5,5,1;10,3,1;20,20,0"))
    ap.add_argument("--episodes", type=int, default=64)
    ap.add_argument("--seed", type=int, default=777)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    world = dataclasses.replace(read_planner(a.planner)[1], moving=True)
    model, _ = read_planner(a.planner, world)
    dmps = [load_dmp(d) for d in a.dmps]
    records = []
    for n, t, cov in a.settings:
        pols = baseline_policies(world, cov, ["dg", "expert"], seed=a.seed)
        pols["current"] = imitation_policy(model, world, cov)
        for i, (path, dmp) in enumerate(zip(a.dmps, dmps, strict=True)):
            pols[f"chain{i}"] = imitation_policy(model, world, cov, dmp)
            thr = run_dg_threshold(path, 0.5)
            pols[f"dmp_dg{i}"] = BeliefPolicy(make_planner("dg", world), dmp, world, cov, thr)
        per = {
            k: cl.episode_rewards(world, p, n, t, cov, a.episodes, a.seed).sum(1)
            for k, p in pols.items()
        }
        scale = 100.0 / float(per["expert"].mean().clamp_min(1e-9))
        ratio = {k: float(v.mean()) * scale for k, v in per.items()}
        rec = {"n_robots": n, "steps": t, "covered_once": cov, "ratio": ratio, "diff": {}}
        print(f"N = {n}, T = {t}, covered_once={cov}, {a.episodes} episodes, seed {a.seed}: "
              + ", ".join(f"{k} {v:.2f}" for k, v in ratio.items()))  # fmt: skip
        for i, path in enumerate(a.dmps):
            others = ["dg", "current", f"dmp_dg{i}"] + (["chain0"] if i else [])
            for o in others:
                d = paired_bootstrap(per[f"chain{i}"] * scale, per[o] * scale)
                rec["diff"][f"chain{i}-{o}"] = d
                print(f"  chain{i} ({path}) - {o}: {format_interval(d, 2)}")
        records.append(rec)
    if a.json:
        a.json.write_text(json.dumps(records, indent=1))
    return records


if __name__ == "__main__":
    main(sys.argv[1:])

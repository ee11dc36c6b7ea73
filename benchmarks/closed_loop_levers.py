"""Closed-loop lever table: trained planners (run folders) against DG and against a baseline run,
on the closed-loop benchmark's seeded episodes, with paired bootstrap intervals.

    python benchmarks/closed_loop_levers.py RUN_BASE RUN_A [RUN_B ...] [--robots 4 10 20 50]
        [--episodes 64] [--steps 20] [--seed 777] [--covered-once] [--spread-colocated]
        [--lone-greedy] [--json out.json]

Every run is scored on the same episodes (static targets; ``--covered-once`` for the saturating
variant); each line gives the run's coverage in % of the per-step Expert, its difference to DG and
to the first run (the baseline), in points of the Expert, with 95 % paired intervals over
episodes. CPU time of the run's training (``metrics.json`` ``cpu_time_s``) is printed beside it,
so levers are compared at their cost. ``--spread-colocated`` also scores every run with an
inference-time rule (not in the library): robots that share a cell take distinct actions, robot
``i`` its ``r``-th best by its logits, ``r`` = the robots of lower id in its cell (merged robots
have the same inputs, hence the same logits, and would otherwise stay merged). ``--lone-greedy``
scores a second rule (not in the library): a robot that hears no neighbour takes the action whose
footprint holds most targets of its own input window (the window minus what the team covered),
lowest action on ties, what DG does for a lone robot. A run trained with another ``world.graph_shift`` (e.g.
``degree``) is scored with its own shift: the scenes, DG and the Expert do not read it.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import torch

from d2coplan.evaluation import closed_loop as cl
from d2coplan.evaluation.scoring import format_interval, paired_bootstrap
from d2coplan.experiments.closed_loop import imitation_policy
from d2coplan.nn import FootprintCounts
from d2coplan.planners import read_planner
from d2coplan.world import N_ACTIONS, WorldConfig, to_edge_index


class SpreadColocated(torch.nn.Module):
    """``policy`` with co-located robots spread over their ranked actions (see the module doc)."""

    def __init__(self, policy) -> None:
        super().__init__()
        self.policy = policy

    def forward(self, td):
        td = self.policy(td)
        logits, cells = td["agents", "logits"], td["agents", "position"].round().long()
        n, a = logits.shape[-2:]
        same = (cells[..., :, None, :] == cells[..., None, :, :]).all(-1)  # [..., N, N]
        lower = torch.ones(n, n, dtype=torch.bool, device=same.device).tril(-1)  # j < i
        rank = (same & lower).sum(-1).clamp(max=a - 1)  # [..., N]
        order = torch.argsort(-logits, dim=-1, stable=True)
        td.set(("agents", "action"), order.gather(-1, rank[..., None]).squeeze(-1))
        return td


class LoneGreedy(torch.nn.Module):
    """``policy`` with every robot that hears no neighbour on its own greedy action (module doc)."""

    def __init__(self, policy, world: WorldConfig) -> None:
        super().__init__()
        self.policy = policy
        self.counts = FootprintCounts(world.step, world.sensing_range)  # any planner's window

    def forward(self, td):
        td = self.policy(td)
        win = td["agents", "window"]
        if ("agents", "covered_window") in td.keys(include_nested=True):
            win = win & ~td["agents", "covered_window"]
        lead, n, w = win.shape[:-3], win.shape[-3], win.shape[-1]
        flat = win.reshape(-1, 1, w, w).float()
        best = self.counts.forward_window(flat)[:, :N_ACTIONS].argmax(1).view(*lead, n)
        edge_index, _ = to_edge_index(td["agents", "graph_shift"].reshape(-1, n, n))
        lone = torch.bincount(edge_index[1], minlength=flat.shape[0]).view(*lead, n) == 0
        td.set(("agents", "action"), torch.where(lone, best, td["agents", "action"]))
        return td


def main(argv: list[str]) -> None:
    """Score the runs and print one line per (team size, run)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--robots", type=int, nargs="+", default=[20])
    ap.add_argument("--episodes", type=int, default=64)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--seed", type=int, default=777)
    ap.add_argument("--covered-once", action="store_true")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--spread-colocated", action="store_true", help="also score the spread rule")
    ap.add_argument("--lone-greedy", action="store_true", help="also score the lone-robot rule")
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    world = WorldConfig()
    cov = bool(a.covered_once)
    out = []
    for n in a.robots:

        def rewards(policy, n=n, w=world):
            return cl.episode_rewards(w, policy, n, a.steps, cov, a.episodes, a.seed)

        base = {
            k: rewards(p) for k, p in cl.baseline_policies(world, cov, ["dg", "expert"]).items()
        }
        expert = base["expert"].sum(1)
        scale = 100.0 / float(expert.mean())
        dg = base["dg"].sum(1) * scale
        first = None
        print(f"N = {n}, T = {a.steps}, {a.episodes} episodes, seed {a.seed}, covered_once={cov}: "
              f"DG {float(dg.mean()):.2f} % of the per-step Expert")  # fmt: skip
        for run in a.runs:
            shift = read_planner(run)[1].graph_shift
            own = dataclasses.replace(world, graph_shift=shift)
            model, _ = read_planner(run, own)  # raises, naming any other field that differs
            mine = rewards(imitation_policy(model, own, cov), w=own).sum(1) * scale
            first = mine if first is None else first
            vs_dg = paired_bootstrap(mine, dg)
            vs_base = paired_bootstrap(mine, first)
            m = run / "metrics.json"
            cpu = json.loads(m.read_text()).get("cpu_time_s") if m.is_file() else None
            row = {"run": str(run), "n_robots": n, "ratio": float(mine.mean()), "vs_dg": vs_dg,
                   "vs_baseline": vs_base, "cpu_time_s": cpu}  # fmt: skip
            out.append(row)
            cpu_s = "" if cpu is None else f"  train cpu {cpu:.0f} s"
            print(f"  {run.name:<16} {row['ratio']:6.2f}  - DG {format_interval(vs_dg, 2)}  - baseline "
                  f"{format_interval(vs_base, 2)}{cpu_s}")  # fmt: skip
            rules = {"spread": SpreadColocated} if a.spread_colocated else {}
            if a.lone_greedy:
                rules["lone"] = lambda p, w=own: LoneGreedy(p, w)
            for name, rule in rules.items():
                got = rewards(rule(imitation_policy(model, own, cov)), w=own).sum(1) * scale
                row[name] = {"ratio": float(got.mean()), "vs_dg": paired_bootstrap(got, dg),
                             "vs_run": paired_bootstrap(got, mine)}  # fmt: skip
                print(f"  {'  + ' + name:<16} {row[name]['ratio']:6.2f}  - DG "
                      f"{format_interval(row[name]['vs_dg'], 2)}  - the run {format_interval(row[name]['vs_run'], 2)}")  # fmt: skip
    if a.json:
        a.json.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main(sys.argv[1:])

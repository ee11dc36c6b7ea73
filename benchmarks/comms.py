"""Coverage when messages get lost: D2CoPlan and DG against the drop probability (issue 23).

    python benchmarks/comms.py [--drops 0,0.1,0.2,0.3,0.5] [--scenes 1600] [--episodes 64]
        [--steps 20] [--robots 20] [--seed 777] [--checkpoint pretrained] [--json PATH]
        [--delays 1,2]

Every message of every round is lost independently with probability p (``d2coplan.world.comm``):
D2CoPlan aggregates what arrived in each of its rounds, DG runs its greedy over the neighbours it
heard from. ``alone`` is p = 1 (every robot plans by itself). The drops use common random numbers
(one uniform per message, lost when below p), so a larger p loses a superset of the messages.

* one-step: ``--scenes`` seeded scenes of the paper world, coverage in % of the Expert's on the
  same scene (mean of per-scene ratios), paired bootstrap 95 % intervals over the scenes;
* closed loop: ``--episodes`` seeded episodes of ``--steps`` steps (``covered_once``: a target
  counts once per episode), episode coverage in points of the Expert's, paired intervals over the
  episodes (:func:`d2coplan.evaluation.closed_loop.compare`);
* late messages (``--delays``, closed loop at drop 0): every neighbour's message ``d`` steps old
  (``CommConfig(delay=d)``), against delay 0.

The planner is the shipped default (``planner.checkpoint=pretrained``) unless ``--checkpoint``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from d2coplan.envs import (
    TARGETS_KEY,
    UNCOVERED_KEY,
    CoverageEnv,
    D2CoPlanPolicy,
    DecentralizedPolicy,
    PlannerPolicy,
)
from d2coplan.evaluation.closed_loop import compare
from d2coplan.evaluation.scoring import format_interval, paired_bootstrap
from d2coplan.nn import message_rounds
from d2coplan.planners import DecentralizedGreedy, Expert
from d2coplan.planners.learned import load_planner
from d2coplan.world import CommConfig, WorldConfig, coverage, drop_messages

PRETRAINED = Path(__file__).resolve().parents[1] / "src" / "d2coplan" / "weights"


def one_step(model, world: WorldConfig, drops: list[float], scenes: int, robots: int, seed: int):
    """Per-scene % of Expert ``{(planner, p): [S]}`` on one seeded batch of scenes."""
    rounds = message_rounds(model)
    env = CoverageEnv(num_envs=scenes, n_robots=robots, world=world, seed=seed)
    td = env.reset()
    sc = env.scenes()
    expert = coverage(world, sc, Expert(world)(sc)).double().clamp_min(1.0)
    u = torch.rand(scenes, robots, rounds, robots, generator=torch.Generator().manual_seed(seed))
    d2c = D2CoPlanPolicy(model, world)
    dg = DecentralizedPolicy(DecentralizedGreedy(world), world)
    out = {}
    for p in [*drops, 1.0]:
        t = td.clone()
        t["agents", "heard"] = drop_messages(t["agents", "adjacency"], p, u)
        for name, pol in (("d2coplan", d2c), ("dg", dg)):
            acts = pol(t.clone())["agents", "action"]
            cov = coverage(world, sc, acts)
            out[(name, p)] = 100.0 * cov.double() / expert
    return out


def closed_loop(model, world, drops, episodes, steps, robots, seed, covered_once=False, delays=()):
    """Per-step team coverage ``{(planner, p): [E, T]}`` (``(planner, "delay", d)`` for
    ``delays``) and the Expert's, same seeded episodes."""
    rounds = message_rounds(model)

    def run(policy, p, delay=0):
        comm = None if p is None else CommConfig(p, rounds=rounds, seed=seed, delay=delay)
        env = CoverageEnv(
            num_envs=episodes,
            n_robots=robots,
            world=world,
            max_steps=steps,
            covered_once=covered_once,
            seed=seed,
            comm=comm,
        )
        env.set_seed(seed)
        return env.rollout(steps, policy)["next", "agents", "reward"][..., 0, 0].double()

    key = UNCOVERED_KEY if covered_once else TARGETS_KEY
    out = {("expert", None): run(PlannerPolicy(Expert(world), world, key), None)}
    for p in [*drops, 1.0]:
        out[("d2coplan", p)] = run(D2CoPlanPolicy(model, world, covered_once=covered_once), p)
        dg = DecentralizedPolicy(DecentralizedGreedy(world), world, covered_once=covered_once)
        out[("dg", p)] = run(dg, p)
    for d in delays:
        pol = D2CoPlanPolicy(model, world, covered_once=covered_once)
        out[("d2coplan", "delay", d)] = run(pol, 0.0, d)
        dg = DecentralizedPolicy(DecentralizedGreedy(world), world, covered_once=covered_once)
        out[("dg", "delay", d)] = run(dg, 0.0, d)
    return out


def label(p: float) -> str:
    return "alone" if p == 1.0 else f"{p:g}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drops", default="0,0.1,0.2,0.3,0.5")
    ap.add_argument("--scenes", type=int, default=1600)
    ap.add_argument("--episodes", type=int, default=64)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--robots", type=int, default=20)
    ap.add_argument("--seed", type=int, default=777)
    ap.add_argument("--checkpoint", default=str(PRETRAINED / "default_planner.pt"))
    ap.add_argument(
        "--covered-once",
        action="store_true",
        help="closed loop with covered_once (saturates: every planner near 100 % of the Expert)",
    )
    ap.add_argument("--delays", default="", help="closed loop: message ages in steps, e.g. 1,2")
    ap.add_argument("--json", default=None, help="also write the numbers here")
    args = ap.parse_args()
    drops = [float(x) for x in args.drops.split(",")]
    delays = [int(x) for x in args.delays.split(",") if x.strip()]
    if any(d < 1 for d in delays):
        raise SystemExit(f"--delays={args.delays}: every value an int >= 1 (delay 0 is drop 0)")
    if any(not 0.0 <= p < 1.0 for p in drops) or drops[0] != 0.0:
        raise SystemExit(f"--drops={args.drops}: start with 0, every value in [0, 1)")
    torch.set_num_threads(1)
    world = WorldConfig()
    model = load_planner(args.checkpoint, world).eval()
    res: dict[str, dict] = {"one_step": {}, "closed_loop": {}}

    one = one_step(model, world, drops, args.scenes, args.robots, args.seed)
    print(f"## one step: {args.scenes} scenes, N = {args.robots}, % of Expert (paired 95 % CI)")
    print("| drop | D2CoPlan | DG | D2CoPlan - DG | D2CoPlan vs drop 0 | DG vs drop 0 |")
    print("|---|---|---|---|---|---|")
    for p in [*drops, 1.0]:
        a, b = one[("d2coplan", p)], one[("dg", p)]
        diff = paired_bootstrap(a, b)
        la = paired_bootstrap(a, one[("d2coplan", 0.0)])
        lb = paired_bootstrap(b, one[("dg", 0.0)])
        print(
            f"| {label(p)} | {a.mean():.2f} | {b.mean():.2f} | {format_interval(diff, 2)} | "
            f"{format_interval(la, 2)} | {format_interval(lb, 2)} |"
        )
        res["one_step"][label(p)] = {
            "d2coplan": float(a.mean()),
            "dg": float(b.mean()),
            "diff": diff,
            "loss_d2coplan": la,
            "loss_dg": lb,
        }

    cov = bool(args.covered_once)
    loop = closed_loop(
        model, world, drops, args.episodes, args.steps, args.robots, args.seed, cov, delays
    )
    print(
        f"\n## closed loop: {args.episodes} episodes x {args.steps} steps, "
        f"{'covered_once' if cov else 'static, no covered_once'}, "
        f"N = {args.robots}, points of Expert (paired 95 % CI)"
    )
    print("| drop | D2CoPlan | DG | D2CoPlan - DG | D2CoPlan vs drop 0 | DG vs drop 0 |")
    print("|---|---|---|---|---|---|")
    for p in [*drops, 1.0]:
        per = {
            "expert": loop[("expert", None)],
            "d2c": loop[("d2coplan", p)],
            "dg": loop[("dg", p)],
            "d2c0": loop[("d2coplan", 0.0)],
            "dg0": loop[("dg", 0.0)],
        }
        c = compare(per, "d2c", ["dg", "d2c0"])
        c_dg = compare(per, "dg", ["dg0"])
        r = c["ratio"]
        print(
            f"| {label(p)} | {r['d2c']:.2f} | {r['dg']:.2f} | {format_interval(c['diff']['dg'], 2)}"
            f" | {format_interval(c['diff']['d2c0'], 2)} | {format_interval(c_dg['diff']['dg0'], 2)} |"
        )
        res["closed_loop"][label(p)] = {
            "d2coplan": r["d2c"],
            "dg": r["dg"],
            "diff": c["diff"]["dg"],
            "loss_d2coplan": c["diff"]["d2c0"],
            "loss_dg": c_dg["diff"]["dg0"],
        }
    if delays:
        print("\n## closed loop, late messages (drop 0): points of Expert (paired 95 % CI)")
        print("| delay | D2CoPlan | DG | D2CoPlan - DG | D2CoPlan vs delay 0 | DG vs delay 0 |")
        print("|---|---|---|---|---|---|")
        res["delay"] = {}
    for d in delays:
        per = {
            "expert": loop[("expert", None)],
            "d2c": loop[("d2coplan", "delay", d)],
            "dg": loop[("dg", "delay", d)],
            "d2c0": loop[("d2coplan", 0.0)],
            "dg0": loop[("dg", 0.0)],
        }
        c, c_dg = compare(per, "d2c", ["dg", "d2c0"]), compare(per, "dg", ["dg0"])
        r = c["ratio"]
        print(
            f"| {d} | {r['d2c']:.2f} | {r['dg']:.2f} | {format_interval(c['diff']['dg'], 2)}"
            f" | {format_interval(c['diff']['d2c0'], 2)} | {format_interval(c_dg['diff']['dg0'], 2)} |"
        )
        res["delay"][str(d)] = {
            "d2coplan": r["d2c"],
            "dg": r["dg"],
            "diff": c["diff"]["dg"],
            "loss_d2coplan": c["diff"]["d2c0"],
            "loss_dg": c_dg["diff"]["dg0"],
        }
    if args.json:
        Path(args.json).write_text(json.dumps({"args": vars(args), **res}, indent=2) + "\n")


if __name__ == "__main__":
    main()

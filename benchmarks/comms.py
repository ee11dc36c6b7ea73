"""Coverage when messages get lost: D2CoPlan and DG against the drop probability (issue 23).

    python benchmarks/comms.py [--drops 0,0.1,0.2,0.3,0.5] [--scenes 1600] [--episodes 64]
        [--steps 20] [--robots 20] [--seed 777] [--checkpoint pretrained] [--json PATH]
        [--delays 1,2] [--dtype-scenes 1600] [--plot PATH] [--drop-trained CKPT]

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
  (``CommConfig(delay=d)``), against delay 0;
* smaller messages (``--dtype-scenes S``): the planner exported to ONNX and run robot by robot
  (:func:`~d2coplan.deploy.run_team`) with float32, float16 and int8 messages on the first ``S``
  one-step scenes; coverage in % of the Expert, paired intervals against float32, bytes per robot
  per decision from the manifest (DG's counted the same way);
* ``--drop-trained CKPT`` adds a second planner (e.g. trained with ``train.comm_drop=0.3``) to the
  drop tables, ``--plot PATH`` draws coverage against the drop probability (one step and closed
  loop, every planner, with "each robot alone" at the right).

The planner is the shipped default (``planner.checkpoint=pretrained``) unless ``--checkpoint``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import torch

from d2coplan.deploy import RobotPrograms, dg_message_bytes, export_planner, robot_inputs, run_team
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
NAMES = {"d2coplan": "D2CoPlan", "drop_trained": "D2CoPlan, drop-trained", "dg": "DG"}
DTYPES = ("float32", "float16", "int8")


def scenes_of(world: WorldConfig, scenes: int, robots: int, seed: int):
    """The benchmark's one-step scenes: the env's first observation and its Scenes."""
    env = CoverageEnv(num_envs=scenes, n_robots=robots, world=world, seed=seed)
    return env.reset(), env.scenes()


def policies_of(models: dict, world: WorldConfig, covered_once: bool = False) -> dict:
    """Fresh env policies: each learned planner of ``models`` and DG, by name."""
    pols = {k: D2CoPlanPolicy(m, world, covered_once=covered_once) for k, m in models.items()}
    pols["dg"] = DecentralizedPolicy(DecentralizedGreedy(world), world, covered_once=covered_once)
    return pols


def one_step(models: dict, world: WorldConfig, drops: list[float], scenes: int, robots: int, seed):
    """Per-scene % of Expert ``{(planner, p): [S]}`` on one seeded batch of scenes."""
    rounds = max(message_rounds(m) for m in models.values())
    td, sc = scenes_of(world, scenes, robots, seed)
    expert = coverage(world, sc, Expert(world)(sc)).double().clamp_min(1.0)
    u = torch.rand(scenes, robots, rounds, robots, generator=torch.Generator().manual_seed(seed))
    policies = policies_of(models, world)
    out = {}
    for p in [*drops, 1.0]:
        t = td.clone()
        t["agents", "heard"] = drop_messages(t["agents", "adjacency"], p, u)
        for name, pol in policies.items():
            acts = pol(t.clone())["agents", "action"]
            out[(name, p)] = 100.0 * coverage(world, sc, acts).double() / expert
    return out


def closed_loop(models, world, drops, episodes, steps, robots, seed, covered_once=False, delays=()):
    """Per-step team coverage ``{(planner, p): [E, T]}`` (``(planner, "delay", d)`` for
    ``delays``) and the Expert's, same seeded episodes."""
    rounds = max(message_rounds(m) for m in models.values())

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
        for name, pol in policies_of(models, world, covered_once).items():
            out[(name, p)] = run(pol, p)
    for d in delays:
        for name, pol in policies_of(models, world, covered_once).items():
            out[(name, "delay", d)] = run(pol, 0.0, d)
    return out


def message_dtypes(model, world: WorldConfig, scenes: int, robots: int, seed: int) -> dict:
    """Coverage in % of the Expert of the per-robot ONNX programs per message dtype, ``[S]`` each,
    and each dtype's bytes per robot per decision (with sender ids, as DG's are counted)."""
    _, sc = scenes_of(world, scenes, robots, seed)
    expert = coverage(world, sc, Expert(world)(sc)).double().clamp_min(1.0)
    out: dict = {"bytes": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for dtype in DTYPES:
            folder = Path(tmp) / dtype
            manifest = export_planner(model, folder, formats=["onnx"], message_dtype=dtype)
            out["bytes"][dtype] = json.loads(manifest.read_text())[
                "message_bytes_per_decision_with_ids"
            ]
            programs = RobotPrograms(folder, "onnx")
            acts = torch.stack(
                [
                    torch.from_numpy(
                        run_team(programs, *robot_inputs(world, sc[b : b + 1])).actions
                    )
                    for b in range(scenes)
                ]
            )
            out[dtype] = 100.0 * coverage(world, sc, acts).double() / expert
    out["bytes"]["dg"] = dg_message_bytes(world)
    return out


def label(p: float) -> str:
    return "alone" if p == 1.0 else f"{p:g}"


def table(part: str, rows: dict, planners: list[str], scores) -> dict:
    """Print one markdown table (a row per setting) and return its numbers for the JSON."""
    learned = [k for k in planners if k != "dg"]
    head = [NAMES[k] for k in planners]
    head += [f"{NAMES[k]} - DG" for k in learned]
    head += [f"{NAMES[k]} vs {part} 0" for k in planners]
    others = learned[1:]  # a second learned planner: its difference to the first, same scenes
    head += [f"{NAMES[k]} - {NAMES[learned[0]]}" for k in others]
    print("| " + part + " | " + " | ".join(head) + " |")
    print("|---" * (len(head) + 1) + "|")
    res = {}
    for lab, key in rows.items():
        r, diff, loss = scores(key)
        cells = [f"{r[k]:.2f}" for k in planners]
        cells += [format_interval(diff[k], 2) for k in learned]
        cells += [format_interval(loss[k], 2) for k in planners]
        cells += [format_interval(diff[f"{k}-first"], 2) for k in others]
        print(f"| {lab} | " + " | ".join(cells) + " |")
        res[lab] = {k: r[k] for k in planners}
        for k in learned:
            res[lab]["diff" if k == "d2coplan" else f"diff_{k}"] = diff[k]
        for k in planners:
            res[lab][f"loss_{k}"] = loss[k]
        for k in others:
            res[lab][f"{k}_minus_{learned[0]}"] = diff[f"{k}-first"]
    return res


def one_step_scores(one: dict, planners: list[str]):
    def scores(p):
        r = {k: float(one[(k, p)].mean()) for k in planners}
        diff = {k: paired_bootstrap(one[(k, p)], one[("dg", p)]) for k in planners if k != "dg"}
        for k in planners[1:-1]:
            diff[f"{k}-first"] = paired_bootstrap(one[(k, p)], one[(planners[0], p)])
        loss = {k: paired_bootstrap(one[(k, p)], one[(k, 0.0)]) for k in planners}
        return r, diff, loss

    return scores


def loop_scores(loop: dict, planners: list[str]):
    def scores(key):
        per = {"expert": loop[("expert", None)]}
        for k in planners:
            per[k], per[f"{k}0"] = loop[(k, *key)], loop[(k, 0.0)]
        r = compare(per, planners[0], [])["ratio"]
        diff = {
            k: compare(per, k, ["dg"])["diff"]["dg"] for k in planners if k != "dg"
        }  # fmt: skip
        loss = {k: compare(per, k, [f"{k}0"])["diff"][f"{k}0"] for k in planners}
        for k in planners[1:-1]:
            diff[f"{k}-first"] = compare(per, k, [planners[0]])["diff"][planners[0]]
        return r, diff, loss

    return scores


def plot(path: str, res: dict, planners: list[str], drops: list[float]) -> None:
    """Coverage (% of the Expert) against the drop probability, one step and closed loop, and
    (when measured) against the message delay in closed loop."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs = [*drops, 1.0]
    delays = sorted(int(d) for d in res.get("delay", {}))
    fig, axes = plt.subplots(1, 3 if delays else 2, figsize=(14 if delays else 10, 3.8))
    for ax, part, title in zip(
        axes, ("one_step", "closed_loop"), ("one step", "closed loop, T = 20"), strict=False
    ):
        for k in planners:
            ax.plot(xs, [res[part][label(p)][k] for p in xs], marker="o", label=NAMES[k])
        ax.set_title(title)
        ax.set_xlabel("drop probability (1.0: each robot alone)")
    if delays:
        ax = axes[2]
        for k in planners:
            ys = [res["closed_loop"]["0"][k]] + [res["delay"][str(d)][k] for d in delays]
            ax.plot([0, *delays], ys, marker="o", label=NAMES[k])
        ax.set_title("closed loop, late messages (drop 0)")
        ax.set_xlabel("message age, steps")
        ax.set_xticks([0, *delays])
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("coverage, % of the per-step Expert")
    axes[0].legend()
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drops", default="0,0.1,0.2,0.3,0.5")
    ap.add_argument("--scenes", type=int, default=1600)
    ap.add_argument("--episodes", type=int, default=64)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--robots", type=int, default=20)
    ap.add_argument("--seed", type=int, default=777)
    ap.add_argument("--checkpoint", default=str(PRETRAINED / "default_planner.pt"))
    ap.add_argument("--drop-trained", default=None, help="a second planner's planner.pt")
    ap.add_argument(
        "--covered-once",
        action="store_true",
        help="closed loop with covered_once (saturates: every planner near 100 % of the Expert)",
    )
    ap.add_argument("--delays", default="", help="closed loop: message ages in steps, e.g. 1,2")
    ap.add_argument("--dtype-scenes", type=int, default=0, help="message dtypes on S scenes")
    ap.add_argument("--plot", default=None, help="draw coverage against drop here (a .png)")
    ap.add_argument("--json", default=None, help="also write the numbers here")
    args = ap.parse_args()
    drops = [float(x) for x in args.drops.split(",")]
    delays = [int(x) for x in args.delays.split(",") if x.strip()]
    if any(d < 1 for d in delays):
        raise SystemExit(f"--delays={args.delays}: every value an int >= 1 (delay 0 is drop 0)")
    if any(not 0.0 <= p < 1.0 for p in drops) or drops[0] != 0.0:
        raise SystemExit(f"--drops={args.drops}: start with 0, every value in [0, 1)")
    if not 0 <= args.dtype_scenes <= args.scenes:
        raise SystemExit(f"--dtype-scenes={args.dtype_scenes}: allowed 0..--scenes={args.scenes}")
    torch.set_num_threads(1)
    world = WorldConfig()
    models = {"d2coplan": load_planner(args.checkpoint, world).eval()}
    if args.drop_trained:
        models["drop_trained"] = load_planner(args.drop_trained, world).eval()
    planners = [*models, "dg"]
    res: dict[str, dict] = {}

    one = one_step(models, world, drops, args.scenes, args.robots, args.seed)
    print(f"## one step: {args.scenes} scenes, N = {args.robots}, % of Expert (paired 95 % CI)")
    rows = {label(p): p for p in [*drops, 1.0]}
    res["one_step"] = table("drop", rows, planners, one_step_scores(one, planners))

    cov = bool(args.covered_once)
    loop = closed_loop(
        models, world, drops, args.episodes, args.steps, args.robots, args.seed, cov, delays
    )
    print(
        f"\n## closed loop: {args.episodes} episodes x {args.steps} steps, "
        f"{'covered_once' if cov else 'static, no covered_once'}, "
        f"N = {args.robots}, points of Expert (paired 95 % CI)"
    )
    rows = {label(p): (p,) for p in [*drops, 1.0]}
    res["closed_loop"] = table("drop", rows, planners, loop_scores(loop, planners))
    if delays:
        print("\n## closed loop, late messages (drop 0): points of Expert (paired 95 % CI)")
        rows = {str(d): ("delay", d) for d in delays}
        res["delay"] = table("delay", rows, planners, loop_scores(loop, planners))
    if args.dtype_scenes:
        s = args.dtype_scenes
        dt = message_dtypes(models["d2coplan"], world, s, args.robots, args.seed)
        print(f"\n## message dtypes: ONNX programs robot by robot, {s} scenes, % of Expert")
        print("| messages | bytes per robot per decision | coverage | vs float32 |")
        print("|---|---|---|---|")
        res["dtype"] = {"bytes": dt["bytes"]}
        for k in DTYPES:
            vs = paired_bootstrap(dt[k], dt["float32"])
            print(
                f"| {k} | {dt['bytes'][k]} | {float(dt[k].mean()):.3f} | {format_interval(vs, 3)} |"
            )
            res["dtype"][k] = {"coverage": float(dt[k].mean()), "vs_float32": vs}
        print(f"| DG (for bytes) | {dt['bytes']['dg']} | | |")
    if args.plot:
        plot(args.plot, res, planners, drops)
    if args.json:
        Path(args.json).write_text(json.dumps({"args": vars(args), **res}, indent=2) + "\n")


if __name__ == "__main__":
    main()

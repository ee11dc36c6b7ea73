"""Runtimes under the decentralized convention: what each robot computes per decision.

    python benchmarks/decentralized.py [--ns 4,10,20,30,40,50] [--scenes 5] [--repeat 5]
        [--checkpoint PATH] [--max-neighbours 32] [--figure docs/figures/runtime_per_robot.png]

Side by side in one process on one thread, for every team size N on the paper world:

* D2CoPlan per robot: each robot's own exported programs (``d2coplan.deploy``), run with
  onnxruntime and with the ``torch.export`` programs, from its own window, its row of S and its
  neighbours' messages (:func:`d2coplan.deploy.run_team`); a robot's time is the sum of its stages;
* DG per robot: each robot's own neighbourhood greedy from the windows its neighbours send it, in
  numpy on its neighbourhood only, as a robot would run it (:func:`d2coplan.deploy.team_dg`);
* team calls (one scene, batched, what a simulator pays): ``LearnedPlanner``, ``Expert``, ``DG``.

Compute only: message transport is reported separately, as bytes. Times are the calling thread's CPU
time (``--clock cpu``, ``time.thread_time``: torch and onnxruntime both compute on the calling
thread with one thread) so that on a shared, loaded machine another process's time slice does not
count; ``--clock wall`` uses ``time.perf_counter``. Each robot's time is its best of ``--repeat``
runs, with the order in which robots run rotated between runs (the first robot to run a program
after the others pays their cache misses: an artefact of simulating the team on one core); the
table gives the slowest robot and the median robot per scene, each the median over ``--scenes``
scenes. The planner is the default recipe (``conf/config.yaml``: count encoder, ``GreedyConv``
over ``pair_overlaps`` edges, gnn [256, 128]), untrained with seeded random biases unless
``--checkpoint`` is given: runtime does not depend on the weights. Every run also checks that the
per-robot actions equal the batched planners', and measures the bytes each robot sends.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from d2coplan.deploy import (
    RobotPrograms,
    dg_message_bytes,
    export_planner,
    robot_inputs,
    run_team,
    team_dg,
)
from d2coplan.deploy.teamcheck import default_planner
from d2coplan.nn.checkpoint import load_model
from d2coplan.planners import DecentralizedGreedy, Expert
from d2coplan.planners.learned import LearnedPlanner
from d2coplan.world import WorldConfig, adjacency, sample_scenes

FIGURE = Path(__file__).resolve().parents[1] / "docs" / "figures" / "runtime_per_robot.png"


CLOCKS = {"cpu": time.thread_time, "wall": time.perf_counter}


def best_time(fn, repeat: int, clock=time.perf_counter) -> float:
    """Best-of-``repeat`` seconds of ``fn()`` read with ``clock``."""
    best = float("inf")
    for _ in range(repeat):
        t = clock()
        fn()
        best = min(best, clock() - t)
    return best


def per_robot(run, n: int, repeat: int) -> tuple[np.ndarray, np.ndarray]:
    """Each robot's best-of-``repeat`` seconds ``[N]`` of a team runner, and its actions ``[N]``.

    ``run(order)`` runs the team with robots in ``order``; each repeat rotates it, so that no robot
    is always the first to run a program after the other programs (cold caches).
    """
    best, actions = None, None
    for r in range(repeat):
        order = np.roll(np.arange(n), -((r * n) // repeat)).tolist()
        acts, secs = run(order)
        best = secs if best is None else np.minimum(best, secs)
        if actions is not None:
            assert np.array_equal(actions, acts)
        actions = acts
    return best, actions


def planner_model(checkpoint: str | None, world: WorldConfig) -> torch.nn.Module:
    """The trained planner of ``checkpoint``, or the default recipe untrained (seeded biases)."""
    if checkpoint:
        return load_model(checkpoint)[0]
    return default_planner(world, seed=0)


def figure(path: Path, ns: list[int], rows: list[dict], title: str) -> None:
    """Per-robot runtimes (slowest and median robot) vs N, team calls for reference."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    series = [
        ("ort", "D2CoPlan, onnxruntime", "tab:blue"),
        ("torch", "D2CoPlan, torch.export", "tab:green"),
        ("dg", "DG", "tab:red"),
    ]
    for key, label, color in series:
        ax.plot(
            ns,
            [1e3 * r[f"{key}_max"] for r in rows],
            "o-",
            color=color,
            label=f"{label}: slowest robot",
        )
        ax.plot(
            ns,
            [1e3 * r[f"{key}_med"] for r in rows],
            "s--",
            color=color,
            alpha=0.6,
            label=f"{label}: median robot",
        )
    ax.plot(
        ns,
        [1e3 * r["team_d2c"] for r in rows],
        ":",
        color="tab:blue",
        alpha=0.5,
        label="D2CoPlan team call (batched, simulation)",
    )
    ax.plot(
        ns,
        [1e3 * r["team_expert"] for r in rows],
        ":",
        color="black",
        alpha=0.5,
        label="Expert team call (centralized)",
    )
    ax.set_xlabel("robots N")
    ax.set_ylabel("ms per decision (compute only)")
    ax.set_yscale("log")
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="lower right", bbox_to_anchor=(1.0, 0.1))
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--ns", default="4,10,20,30,40,50")
    ap.add_argument("--scenes", type=int, default=5)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--clock", choices=sorted(CLOCKS), default="cpu")
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--max-neighbours", type=int, default=32, help="D of the exported programs")
    ap.add_argument("--figure", default=str(FIGURE))
    args = ap.parse_args()
    torch.set_num_threads(1)
    ns = [int(n) for n in args.ns.split(",")]
    world = WorldConfig()
    model = planner_model(args.checkpoint, world)
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        manifest = export_planner(model, tmp, max_neighbours=args.max_neighbours)
        ort_progs = RobotPrograms(tmp, "onnx", threads=1)
        torch_progs = RobotPrograms(tmp, "torch")
        meta = json.loads(manifest.read_text())
        rows = run_all(world, model, ort_progs, torch_progs, ns, args)
    load1 = os.getloadavg()
    d2c_bytes = meta["message_bytes_per_decision"]
    dg_bytes = dg_message_bytes(world)
    what = f"checkpoint {args.checkpoint}" if args.checkpoint else "untrained default recipe"
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} thread, onnxruntime 1 thread; "
        f"{os.cpu_count()} CPUs, load average {load0[0]:.1f} before / {load1[0]:.1f} after"
    )
    print(
        f"planner: {what} ({meta['encoder']}, {'+'.join(meta['layers'])}, gnn "
        f"{meta['gnn_features']}, {meta['message_rounds']} message rounds, max_neighbours "
        f"{meta['max_neighbours']}); {args.scenes} scenes per N, "
        f"best of {args.repeat} per robot"
    )
    print()
    print(
        "| N | D2CoPlan ort slowest / median ms | D2CoPlan torch slowest / median ms | "
        "DG slowest / median ms | team D2CoPlan / Expert / DG ms | ort/DG slowest | "
        "D2CoPlan team/Expert | max degree |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['n']} | {1e3 * r['ort_max']:.3f} / {1e3 * r['ort_med']:.3f} | "
            f"{1e3 * r['torch_max']:.3f} / {1e3 * r['torch_med']:.3f} | "
            f"{1e3 * r['dg_max']:.3f} / {1e3 * r['dg_med']:.3f} | "
            f"{1e3 * r['team_d2c']:.2f} / {1e3 * r['team_expert']:.2f} / {1e3 * r['team_dg']:.2f} | "
            f"{r['ort_max'] / r['dg_max']:.2f} | {r['team_d2c'] / r['team_expert']:.2f} | "
            f"{r['max_degree']} |"
        )
    print()
    print(
        f"messages per robot per decision: D2CoPlan sends {d2c_bytes} B (measured: "
        f"{sorted({r['sent'] for r in rows})} B) in "
        f"{meta['message_rounds']} rounds (float32 {meta['message_floats']}), receives degree x "
        f"{d2c_bytes} B; DG sends {dg_bytes} B in 1 round (packed window bits + cell + id), "
        f"receives degree x {dg_bytes} B"
    )
    for r in rows:
        print(
            f"  N={r['n']}: busiest robot receives D2CoPlan {r['max_degree'] * d2c_bytes} B, "
            f"DG {r['max_degree'] * dg_bytes} B"
        )
    first, last = rows[0], rows[-1]
    print()
    checks = [
        (
            f"D2CoPlan slowest robot (ort) <= 1/2 DG slowest robot at N={last['n']}",
            last["ort_max"] / last["dg_max"],
            0.5,
        ),
        (
            f"flat: D2CoPlan slowest robot (ort) N={last['n']} / N={first['n']} <= 1.5",
            last["ort_max"] / first["ort_max"],
            1.5,
        ),
        (
            f"team call: D2CoPlan <= 1/2 Expert at N={last['n']}",
            last["team_d2c"] / last["team_expert"],
            0.5,
        ),
    ]
    for name, value, bound in checks:
        print(f"{'MET ' if value <= bound else 'MISS'} {name}: {value:.3f} (bound {bound})")
    title = (
        f"Per-robot convention, compute only ({args.clock} time), 1 thread\n"
        f"{what}; {os.cpu_count()}-CPU machine at load {load0[0]:.1f}-{load1[0]:.1f}"
    )
    figure(Path(args.figure), ns, rows, title)
    print(f"wrote {args.figure}")


def run_all(world, model, ort_progs, torch_progs, ns, args) -> list[dict]:
    """Time every method on ``args.scenes`` scenes per team size; check the actions agree."""
    learned, expert, dg = LearnedPlanner(model, world), Expert(world), DecentralizedGreedy(world)
    clock = CLOCKS[args.clock]
    rows = []
    for n in ns:
        scenes = sample_scenes(world, args.scenes, n, torch.Generator().manual_seed(1000 + n))
        learned(scenes[0:1]), expert(scenes[0:1]), dg(scenes[0:1])  # warm-up
        acc: dict[str, list[float]] = {}
        sent: set[int] = set()
        max_degree = 0
        for b in range(args.scenes):
            scene = scenes[b : b + 1]
            inputs = robot_inputs(world, scene)
            ref = learned(scene)[0].numpy()
            for key, progs in (("ort", ort_progs), ("torch", torch_progs)):

                def run(order, progs=progs, inputs=inputs, sent=sent):
                    res = run_team(progs, *inputs, clock=clock, order=order)
                    sent.update(int(b) for b in res.bytes_sent)
                    return res.actions, res.compute_s

                secs, acts = per_robot(run, n, args.repeat)
                assert np.array_equal(acts, ref), f"{key} programs differ from LearnedPlanner"
                acc.setdefault(f"{key}_max", []).append(float(secs.max()))
                acc.setdefault(f"{key}_med", []).append(float(np.median(secs)))
            secs, acts = per_robot(
                lambda order, s=scene: team_dg(world, s, clock, order), n, args.repeat
            )
            assert np.array_equal(acts, dg(scene)[0].numpy()), "per-robot DG differs from DG"
            acc.setdefault("dg_max", []).append(float(secs.max()))
            acc.setdefault("dg_med", []).append(float(np.median(secs)))
            for key, planner in (("team_d2c", learned), ("team_expert", expert), ("team_dg", dg)):
                t = best_time(lambda s=scene, p=planner: p(s), args.repeat, clock)
                acc.setdefault(key, []).append(t)
            max_degree = max(max_degree, int(adjacency(world, scene.robots).sum(-1).max()))
        assert len(sent) == 1, f"robots sent different byte counts: {sorted(sent)}"
        row = {"n": n, "max_degree": max_degree, "sent": sent.pop()}
        row.update({k: statistics.median(v) for k, v in acc.items()})
        rows.append(row)
        print(f"N={n} done", flush=True)
    return rows


if __name__ == "__main__":
    main()

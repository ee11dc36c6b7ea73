"""The paper's Fig. 4 and Fig. 5: coverage and runtime vs team size (``evaluate=scaling``).

For every team size N in ``evaluate.n_robots`` it samples ``evaluate.trials`` scenes (seeded by
``evaluate.seed`` and N), runs Expert, DG, Random and D2CoPlan (``planner.checkpoint``) on them and
records the targets covered (mean, median, quartiles) and each scene's ratio to the Expert.

Runtime is the wall time of one decision (one scene), the median over ``evaluate.timing_trials``
scenes after one warm-up call, under three conventions (docs/conventions.md):

* ``team_s`` — one planner call over the whole team on this machine (what a simulator pays);
* ``per_robot_s`` — what one robot pays when each robot runs its own copy in parallel: DG is the
  slowest robot's greedy over its own 1-hop neighbourhood (each robot's sub-problem timed on its
  own; message exchange not modelled), D2CoPlan is one batched forward pass over the team / N,
  Random is team / N; the Expert is centralized, so its number is the team call;
* ``paper_s`` — the paper's figures: Expert one call over the team, DG the slowest robot's greedy,
  D2CoPlan one batched forward pass over the team (the full planner call: maps, graph, network).

Fig. 4/5 (``fig4_expert_scaling.png``, ``fig5_dg_scaling.png``) use ``paper_s``;
``runtime_conventions.png`` shows all three. When ``planner.checkpoint`` is null and
``evaluate.train_if_missing`` is true, a model is first trained with the run's ``data``/``train``
config (into ``<run dir>/train``); otherwise a missing checkpoint is an error.
"""

from __future__ import annotations

import csv
import logging
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

from .. import plotting
from ..files import atomic_write_text
from ..paths import resolve_checkpoint
from ..pipeline import resolve_device, train_planner, world_of
from ..planners import make_planner, planner_file
from ..planners.greedy import greedy_assign
from ..seeds import stream_generator
from ..world import adjacency, coverage, footprints, sample_scenes

if TYPE_CHECKING:
    from ..config.types import Config

log = logging.getLogger(__name__)

#: ``expert_loop`` is the straightforward loop Expert (``planners.reference.expert_ref``, the paper's
#: kind of implementation): the same actions as ``expert`` (tested), timed only.
PLANNERS = ("expert", "dg", "random", "d2coplan", "expert_loop")
CONVENTIONS = ("team_s", "per_robot_s", "paper_s")


@dataclass
class ScalingConfig:
    """``conf/evaluate/scaling.yaml``: the paper's Fig. 4 and Fig. 5."""

    kind: str = "scaling"
    n_robots: list[int] = field(default_factory=lambda: [4, 6, 8, 10, 20, 30, 40, 50])
    trials: int = 20
    timing_trials: int = 5
    planners: list[str] = field(default_factory=lambda: list(PLANNERS))
    batch_size: int = 100
    seed: int = 1234
    train_if_missing: bool = True

    def __post_init__(self) -> None:
        bad = [p for p in self.planners if p not in PLANNERS]
        if bad:
            raise ValueError(
                f"unknown planner(s) {bad} in evaluate.planners; allowed: {list(PLANNERS)}"
            )
        if int(self.trials) < 1 or int(self.timing_trials) < 1:
            raise ValueError("evaluate.trials and evaluate.timing_trials must be >= 1")
        if int(self.batch_size) < 1:
            raise ValueError(
                f"evaluate.batch_size={self.batch_size} is out of range; allowed: >= 1"
            )
        bad_n = [n for n in self.n_robots if int(n) < 1]
        if not self.n_robots or bad_n:
            raise ValueError(f"evaluate.n_robots={list(self.n_robots)}: team sizes must be >= 1")


def learned_planner(config: Config, output_dir: Path, world) -> tuple[Any, Path]:
    """D2CoPlan from ``planner.checkpoint`` (or trained now, see the module docstring)."""

    path = getattr(config.planner, "checkpoint", None)
    if path is None:
        if not config.evaluate.train_if_missing:
            raise ValueError(
                "evaluate needs a trained D2CoPlan: pass planner.checkpoint=PATH (the planner.pt "
                "written by python -m d2coplan.train), set evaluate.train_if_missing=true, or drop "
                "d2coplan from evaluate.planners"
            )
        log.warning("planner.checkpoint is null: training a D2CoPlan first (into %s)", output_dir)
        metrics = train_planner(
            world,
            config.planner,
            config.data,
            config.train,
            output_dir / "train",
            config.seed,
            config.device,
        )
        path = metrics["checkpoint"]
    path = planner_file(resolve_checkpoint(path))
    if not path.is_file():
        raise FileNotFoundError(f"planner.checkpoint={path} does not exist")
    device = resolve_device(str(config.device))
    trusted = config.planner.trusted_modules
    planner = make_planner(
        "d2coplan", world, checkpoint=path, device=device, trusted_modules=trusted
    )
    return planner, path


def _in_batches(planner: Callable, scenes, batch_size: int) -> torch.Tensor:
    b = scenes.batch_size[0]
    return torch.cat([planner(scenes[i : i + batch_size]) for i in range(0, b, batch_size)])


def _time(fn: Callable[[], Any]) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def dg_slowest_robot_s(world, scene) -> float:
    """Seconds of the slowest robot's own greedy over its 1-hop neighbourhood (one scene)."""

    fp = footprints(world, scene)  # [1, N, A, 4]
    n = fp.shape[1]
    hood = adjacency(world, scene.robots)[0] | torch.eye(n, dtype=torch.bool)
    worst = 0.0
    for i in range(n):
        members = hood[i].nonzero().squeeze(1)  # sorted, so ties break as in DG
        ego = (members == i).nonzero()[0]
        boxes = fp[:, members]
        worst = max(worst, _time(lambda b=boxes, e=ego: greedy_assign(scene.targets, b, ego=e)))
    return worst


def _timings(name: str, planner: Callable, world, scenes, n_trials: int) -> dict[str, float]:
    n = scenes.n_robots
    one = scenes[0:1]
    planner(one)  # warm-up (lazy init, allocator)
    team, per_robot = [], []
    for i in range(min(n_trials, scenes.batch_size[0])):
        scene = scenes[i : i + 1]
        t = _time(lambda s=scene: planner(s))
        team.append(t)
        if name == "dg":
            per_robot.append(dg_slowest_robot_s(world, scene))
        elif name in ("expert", "expert_loop"):
            per_robot.append(t)
        else:
            per_robot.append(t / n)
    team_s, per_robot_s = statistics.median(team), statistics.median(per_robot)
    paper_s = per_robot_s if name == "dg" else team_s
    return {"team_s": team_s, "per_robot_s": per_robot_s, "paper_s": paper_s}


def _quantile(x: torch.Tensor, q: float) -> float:
    return float(torch.quantile(x.double(), q))


def run(config: Config, output_dir: str | Path) -> dict[str, Any]:
    """Run the scaling experiment; writes CSV, markdown and PNGs into ``output_dir``."""

    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    ev: ScalingConfig = config.evaluate
    world = world_of(config.world)
    names = [str(p) for p in ev.planners]
    ns = [int(n) for n in ev.n_robots]

    planners: dict[str, Callable] = {
        name: make_planner(name, world, seed=int(config.seed))
        for name in ("expert", "dg", "random")
    }
    if "expert_loop" in names:
        planners["expert_loop"] = make_planner("expert_loop", world)
    checkpoint = None
    if "d2coplan" in names:
        planners["d2coplan"], checkpoint = learned_planner(config, output_dir, world)

    rows: list[dict[str, Any]] = []
    trials: list[dict[str, Any]] = []
    cov: dict[str, dict[int, list[float]]] = {p: {} for p in names}
    times: dict[str, dict[str, dict[int, float]]] = {c: {p: {} for p in names} for c in CONVENTIONS}
    for n in ns:
        g = stream_generator("scaling", ev.seed, n)  # never the training chunks' seeds
        scenes = sample_scenes(world, int(ev.trials), n, g)
        expert_acts = _in_batches(planners["expert"], scenes, int(ev.batch_size))
        expert_cov = coverage(world, scenes, expert_acts)
        for name in names:
            acts = (
                expert_acts
                if name in ("expert", "expert_loop")
                else _in_batches(planners[name], scenes, int(ev.batch_size))
            )
            c = coverage(world, scenes, acts)
            ratio = c.double() / expert_cov.double().clamp_min(1)
            tm = _timings(name, planners[name], world, scenes, int(ev.timing_trials))
            cov[name][n] = c.tolist()
            for conv in CONVENTIONS:
                times[conv][name][n] = tm[conv]
            rows.append(
                {
                    "n_robots": n,
                    "planner": name,
                    "trials": len(c),
                    "covered_mean": float(c.double().mean()),
                    "covered_median": _quantile(c, 0.5),
                    "covered_q1": _quantile(c, 0.25),
                    "covered_q3": _quantile(c, 0.75),
                    "covered_min": int(c.min()),
                    "covered_max": int(c.max()),
                    "ratio_vs_expert": float(ratio.mean()),
                    **tm,
                }
            )
            trials += [
                {"n_robots": n, "trial": t, "planner": name, "covered": int(v)}
                for t, v in enumerate(c.tolist())
            ]
        log.info("N=%d done", n)

    files = write_outputs(output_dir, rows, trials, cov, times, ns, names, plotting)
    table = markdown_table(rows)
    print(table, flush=True)
    return {
        "rows": rows,
        "coverage": cov,  # planner -> team size -> per-scene coverage (same scenes per size)
        "files": {k: str(v) for k, v in files.items()},
        "checkpoint": None if checkpoint is None else str(checkpoint),
    }


def markdown_table(rows: list[dict[str, Any]]) -> str:
    """Coverage and the three runtime conventions per team size and planner."""
    head = (
        "| N | planner | covered mean | median | Q1 | Q3 | % of Expert | team s | per-robot s "
        "| paper s |\n|---|---|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for r in rows:
        lines.append(
            f"| {r['n_robots']} | {r['planner']} | {r['covered_mean']:.1f} | "
            f"{r['covered_median']:.1f} | {r['covered_q1']:.1f} | {r['covered_q3']:.1f} | "
            f"{100 * r['ratio_vs_expert']:.2f} | {r['team_s']:.2e} | {r['per_robot_s']:.2e} | "
            f"{r['paper_s']:.2e} |"
        )
    return "\n".join(lines)


def _csv_text(rows: list[dict[str, Any]]) -> str:
    import io

    buf = io.StringIO()
    if rows:
        w = csv.DictWriter(buf, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return buf.getvalue()


def write_outputs(output_dir, rows, trials, cov, times, ns, names, plotting) -> dict[str, Path]:
    """``scaling.csv``, ``scaling_trials.csv``, ``scaling.md`` and the figures."""
    files = {
        "csv": output_dir / "scaling.csv",
        "trials_csv": output_dir / "scaling_trials.csv",
        "markdown": output_dir / "scaling.md",
    }
    atomic_write_text(_csv_text(rows), files["csv"])
    atomic_write_text(_csv_text(trials), files["trials_csv"])
    note = (
        "# Scaling (paper Fig. 4 / Fig. 5)\n\n"
        "Runtime per decision (one scene): `team s` = one call over the team; `per-robot s` = "
        "DG's slowest robot's neighbourhood greedy, D2CoPlan's and Random's team call / N, "
        "Expert's team call; `paper s` = Expert team, DG slowest robot, D2CoPlan one batched "
        "forward pass over the team (used in the figures).\n\n"
    )
    atomic_write_text(note + markdown_table(rows) + "\n", files["markdown"])
    figures = {
        "fig4": (
            "fig4_expert_scaling.png",
            [p for p in ("expert", "expert_loop", "d2coplan") if p in names],
            "Expert vs D2CoPlan",
        ),
        "fig5": ("fig5_dg_scaling.png", ["dg", "d2coplan"], "DG vs D2CoPlan"),
        "all": ("scaling_all.png", names, "all planners"),
    }
    for key, (fname, wanted, title) in figures.items():
        present = [p for p in wanted if p in names]
        if present:
            files[key] = plotting.scaling_figure(
                output_dir / fname,
                {p: cov[p] for p in present},
                {p: times["paper_s"][p] for p in present},
                ns,
                present,
                title=f"{title} (runtime: paper convention)",
            )
    files["runtime"] = plotting.runtime_conventions_figure(
        output_dir / "runtime_conventions.png", times, ns, names
    )
    return files

"""The report's closed-loop part: RL fine-tuning of the report's planner, then every planner in
closed loop (``experiment=closed_loop``) on the same seeded episodes.

The RL run (``python -m d2coplan.rl`` from the report's imitation planner, with the scale's
``closed_loop.rl`` dict applied to ``conf/rl.yaml``) goes through
:func:`d2coplan.reuse.run_or_reuse`, so a second report reuses it; the closed-loop evaluation
(Random, DG, the per-step Expert, imitation and RL D2CoPlan; static and moving targets, with and
without ``covered_once``) always runs anew, with the scale's ``closed_loop.evaluate`` dict applied
to ``conf/evaluate/closed_loop.yaml``. :func:`run_chain` adds the design card's chain (the frozen
regime's DMP feeding the report's planner) in closed loop to the Fig. 6 / Fig. 7 section.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from ...config.loader import compose_rl, override, patched
from ...paths import CURVE_FILE, DMP_FILE
from ...pipeline import cache_root, run_or_reuse, world_of
from ...rl.ppo import PLANNER, train_rl
from .. import closed_loop
from .options import group_option
from .util import Section, strip_cache_dirs, with_checkpoint


def rl_options(rep: Any, checkpoint: str):
    """``conf/rl.yaml`` as an :class:`~d2coplan.rl.config.RLConfig` for the report's world and
    planner, with the scale's ``closed_loop.rl`` dict applied."""

    rl = compose_rl([override("checkpoint", checkpoint)])
    rl = dataclasses.replace(
        rl,
        world=world_of(rep.base.world),
        progress=False,
        logger="none",
        seed=int(rep.base.seed),
    )
    return patched(rl, dict(rep.scale.closed_loop).get("rl") or {}, "report.closed_loop.rl")


def run_closed_loop(rep: Any, sec: Section) -> None:
    """RL from the report's planner (cached), then the closed-loop benchmark; table and plot."""

    planner = rep.planner(rep.scale.train_n_robots)
    sec.reuse.append(planner.to_dict())
    rl = rl_options(rep, str(planner.checkpoint))
    payload = strip_cache_dirs(
        {"planner": planner.key, "rl": {**dataclasses.asdict(rl), "checkpoint": None}}
    )

    def fine_tune(folder):
        m = train_rl(rl, folder)
        return {"iterations": m["iterations_done"], "train_wall_s": m["train_wall_s"]}

    root = cache_root(rep.base, rep.opts.cache_dir)
    r = run_or_reuse("rl", payload, fine_tune, root, label="RL fine-tuning")
    rep.reuses.append(r)
    sec.reuse.append(r.to_dict())
    opts = patched(
        group_option("evaluate", "closed_loop"),
        {
            **(dict(rep.scale.closed_loop).get("evaluate") or {}),
            "rl_checkpoint": str(r.folder / PLANNER),
        },
        "report.closed_loop.evaluate",
    )
    out = rep.out / "closed_loop"
    res = closed_loop.run(with_checkpoint(rep.base, planner.checkpoint, evaluate=opts), out)
    sec.numbers = {"results": res["results"], "rl": {**r.metrics, "key": r.key}}
    sec.body = (
        f"The report's {rep.scale.train_n_robots}-robot planner (imitation) and that planner "
        f"fine-tuned by `python -m d2coplan.rl` ({rl.collector.iterations} PPO iterations, "
        f"{rl.algorithm}, reward {rl.reward}, covered_once={rl.covered_once}, T = {rl.max_steps}, "
        f"{rl.n_robots} robots, static targets), against Random, DG and the Expert replanning "
        "greedily every step (centralized, privileged). Paper: imitation only; RL is its named "
        "next step, so there is no paper value.\n\n"
        + (out / "closed_loop.md").read_text().strip()
        + "\n"
    )
    sec.figures.append(rep.figure(out / "closed_loop_coverage.png", "closed_loop_coverage.png"))
    if (r.folder / CURVE_FILE).is_file():
        sec.figures.append(rep.figure(r.folder / CURVE_FILE, "rl_learning_curve.png"))


#: the chain's closed-loop settings (moving targets): 20 robots T = 20 without covered_once, and the
#: two covered_once settings with headroom; a scale's ``dmp.closed_loop`` dict is applied on top
CHAIN = {
    "planners": ["dg", "expert", "imitation", "dmp_dg"],
    "n_robots": [20],
    "steps": [20],
    "moving": [True],
    "covered_once": [False],
    "settings": [
        {"n_robots": 5, "steps": 5, "moving": True, "covered_once": True},
        {"n_robots": 10, "steps": 3, "moving": True, "covered_once": True},
    ],
}


def run_chain(rep: Any, sec: Any, regimes: Path, planner_checkpoint: Any) -> str:
    """The frozen regime's DMP -> the report's planner over whole episodes (experiment=closed_loop,
    moving targets) against DG on true windows and DG on the same DMP's belief; the section's
    markdown (empty when ``report.dmp.closed_loop`` is null or the frozen regime did not run)."""
    extra = dict(rep.scale.dmp).get("closed_loop", {})
    dmp = regimes / "frozen" / DMP_FILE
    if extra is None or not dmp.is_file():
        return ""
    opts = patched(
        group_option("evaluate", "closed_loop"),
        {**CHAIN, **extra, "dmp_checkpoint": str(dmp), "rl_checkpoint": None},
        "report.dmp.closed_loop",
    )
    out = rep.out / "dmp_closed_loop"
    res = closed_loop.run(with_checkpoint(rep.base, planner_checkpoint, evaluate=opts), out)
    sec.numbers["closed_loop"] = res["results"]
    sec.figures.append(rep.figure(out / "closed_loop_coverage.png", "dmp_closed_loop.png"))
    return (
        "**The chain in closed loop.** The frozen regime's DMP feeding the report's planner "
        "(imitation = the chain: DMP -> D2CoPlan), DG on the true windows (dg) and DG on the same "
        "DMP's belief (dmp_dg), moving targets, against the Expert replanning every step on true "
        "maps. Paper: one-step only, so there is no paper value.\n\n"
        + (out / "closed_loop.md").read_text().strip()
        + "\n\n"
    )

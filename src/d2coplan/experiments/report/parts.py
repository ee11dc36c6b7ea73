"""The report's parts: each runs one experiment of the paper at the report's scale."""

from __future__ import annotations

import dataclasses
import logging
import os
import shutil
import time
import traceback
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ...hydra_config import patched
from ...pipeline import world_of
from .options import (
    FIGURES,
    ReportConfig,
    ScaleOptions,
    base_config,
    generalization_options,
    group_option,
    scaling_options,
)
from .util import machine_info, strip_cache_dirs, yes_no

if TYPE_CHECKING:
    from ...configs import Config

log = logging.getLogger(__name__)


@dataclass
class Section:
    """One part of the report: markdown body, figures, numbers, or the error that stopped it."""

    name: str
    title: str
    body: str = ""
    figures: list[str] = field(default_factory=list)  # paths relative to the report
    numbers: dict[str, Any] = field(default_factory=dict)
    error: str | None = None
    seconds: float = 0.0
    reuse: list[dict[str, Any]] = field(default_factory=list)


def with_checkpoint(config: Config, checkpoint: Any, **groups: Any) -> Config:
    """``config`` with ``planner.checkpoint`` set and the given groups (``evaluate=...``) replaced."""
    planner = dataclasses.replace(config.planner, checkpoint=str(checkpoint))
    return dataclasses.replace(config, planner=planner, **groups)


class Report:
    """Runs the parts and collects their sections (``run`` is the entry point)."""

    def __init__(self, config: Config, output_dir: Path) -> None:
        self.config, self.out = config, output_dir
        self.opts: ReportConfig = config.evaluate
        self.scale: ScaleOptions = config.report if config.report is not None else ScaleOptions()
        self.base = base_config(config, self.scale)
        self.fig_dir = output_dir / FIGURES
        self.fig_dir.mkdir(parents=True, exist_ok=True)
        self.reuses: list[Any] = []
        from ...reuse import cache_root

        self.cache_root = cache_root(self.base, self.opts.cache_dir)

    # -- helpers ----------------------------------------------------------------------------

    def planner(self, n_robots: int | None = None, density: float | None = None):
        """Train or reuse the planner of the base config at ``n_robots`` / ``density``."""
        from ...reuse import train_or_reuse

        r = train_or_reuse(self.at(n_robots, density), cache_dir=self.opts.cache_dir)
        log.info("%s", r.describe())
        self.reuses.append(r)
        return r

    def figure(self, src: str | Path, name: str) -> str:
        """Copy ``src`` into ``figures/name``; returns the path relative to the report."""
        dst = self.fig_dir / name
        shutil.copyfile(src, dst)
        return f"{FIGURES}/{name}"

    def at(self, n_robots: int | None = None, density: float | None = None) -> Config:
        """The base config with the training team size and/or target density replaced."""
        c = self.base
        if n_robots is not None:
            c = dataclasses.replace(c, data=dataclasses.replace(c.data, n_robots=int(n_robots)))
        if density is not None:
            c = dataclasses.replace(c, world=dataclasses.replace(c.world, density=float(density)))
        return c

    def _gen_options(self, axis: str, test: list) -> Any:
        return generalization_options(self.scale, axis, test, self.opts.cache_dir)

    # -- parts ------------------------------------------------------------------------------

    def scaling(self, sec: Section) -> None:
        """Fig. 4/5: D2CoPlan vs Expert, DG and Random over team sizes."""
        from .. import scaling

        r = self.planner(self.scale.train_n_robots)
        sec.reuse.append(r.to_dict())
        ev = scaling_options(self.scale)
        res = scaling.run(
            with_checkpoint(self.base, r.checkpoint, evaluate=ev), self.out / "scaling"
        )
        rows = res["rows"]
        sec.numbers = {"rows": rows, "checkpoint": str(r.checkpoint)}
        by = {(x["n_robots"], x["planner"]): x for x in rows}
        ns = sorted({x["n_robots"] for x in rows})
        lines = [
            f"D2CoPlan trained on {self.scale.train_n_robots} robots; {ev.trials} test scenes per "
            f"team size (paper: 1000), runtime = median over {ev.timing_trials} single decisions, "
            "paper convention (Expert: one call over the team; DG: the slowest robot's greedy over "
            "its neighbourhood; D2CoPlan: one batched forward pass over the team). Timings come "
            f"from this machine (1-minute load average {machine_info()['load_avg_1m']} on "
            f"{os.cpu_count()} cores when the part ended): on a shared CPU they are noisy.",
            "",
            "`Expert (loop)` is the straightforward loop Expert (the same actions as our batched "
            "one), the kind of Expert the paper's speed-ups are measured against.",
            "",
            "| N | Expert covered | D2CoPlan % of Expert | DG % | Random % | Expert s | "
            "Expert (loop) s | DG s | D2CoPlan s | Expert / D2CoPlan | Expert (loop) / D2CoPlan "
            "| DG / D2CoPlan |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]

        def pct(n: int, p: str) -> str:
            return f"{100 * by[(n, p)]['ratio_vs_expert']:.2f}" if (n, p) in by else "-"

        def sec_(n: int, p: str) -> str:
            return f"{by[(n, p)]['paper_s']:.2e}" if (n, p) in by else "-"

        def speed(n: int, a: str, b: str) -> str:
            if (n, a) in by and (n, b) in by and by[(n, b)]["paper_s"] > 0:
                return f"{by[(n, a)]['paper_s'] / by[(n, b)]['paper_s']:.2g}x"
            return "-"

        for n in ns:
            cov = f"{by[(n, 'expert')]['covered_mean']:.1f}" if (n, "expert") in by else "-"
            lines.append(
                f"| {n} | {cov} | {pct(n, 'd2coplan')} | {pct(n, 'dg')} | {pct(n, 'random')} | "
                f"{sec_(n, 'expert')} | {sec_(n, 'expert_loop')} | {sec_(n, 'dg')} | "
                f"{sec_(n, 'd2coplan')} | {speed(n, 'expert', 'd2coplan')} | "
                f"{speed(n, 'expert_loop', 'd2coplan')} | {speed(n, 'dg', 'd2coplan')} |"
            )
        ours = [100 * by[(n, "d2coplan")]["ratio_vs_expert"] for n in ns if (n, "d2coplan") in by]
        nmax = max(ns)
        summary = [
            "",
            "| claim | paper | ours |",
            "|---|---|---|",
            f"| D2CoPlan coverage, % of Expert, N = {ns[0]}...{nmax} | 92-96 % (N = 4...50) | "
            + (f"{min(ours):.1f}-{max(ours):.1f} %" if ours else "-")
            + " |",
            f"| D2CoPlan speed-up over Expert at N = {nmax} | > 100x (N = 50) | "
            f"{speed(nmax, 'expert', 'd2coplan')} over our batched Expert, "
            f"{speed(nmax, 'expert_loop', 'd2coplan')} over the loop Expert |",
            f"| D2CoPlan vs DG coverage | about equal | D2CoPlan {pct(nmax, 'd2coplan')} % vs DG "
            f"{pct(nmax, 'dg')} % at N = {nmax} |",
            f"| D2CoPlan speed-up over DG at N = {nmax} | ~2x (N = 50) | "
            f"{speed(nmax, 'dg', 'd2coplan')} |",
        ]
        sec.body = "\n".join(lines + summary)
        files = res["files"]
        for key, name in (
            ("fig4", "fig4_expert_scaling.png"),
            ("fig5", "fig5_dg_scaling.png"),
            ("runtime", "runtime_conventions.png"),
        ):
            if key in files:
                sec.figures.append(self.figure(files[key], name))

    def _table(self, sec: Section, axis: str, train: list, test: list, key: str, title: str):
        from ..generalization import evaluate_row, write_table

        opts = self._gen_options(axis, test)
        rows = []
        for value in train:
            c = self.at(n_robots=value) if axis == "n_robots" else self.at(density=value)
            c = dataclasses.replace(c, evaluate=opts)
            row = evaluate_row(c, self.out / key / f"train_{value}", opts)
            rows.append(row)
            sec.reuse.append(row["reuse"])
            self.reuses.append(row["reuse"])
        table = write_table(rows, self.out / key, title)
        sec.numbers = {k: table[k] for k in ("axis", "train", "test", "ratio", "dg_ratio")}
        scale = rows[0]["train_metrics"].get("scale") or {}
        sec.body = (
            f"Cell: mean over {opts.trials} test scenes (paper: 1000) of D2CoPlan coverage / "
            "Expert coverage, in %; the paper's value in parentheses. Planners trained on "
            f"{scale.get('n_scenes', '?')} scenes for {scale.get('epochs', '?')} epochs.\n\n"
            f"{table['markdown']}\n"
        )
        if table["dg_markdown"]:
            sec.body += f"\nDG on the same test scenes, for reference:\n\n{table['dg_markdown']}\n"
        sec.figures.append(self.figure(table["files"]["png"], f"{key}.png"))

    def table1(self, sec: Section) -> None:
        """Table I: train x test team sizes."""
        t = self.scale.table1
        self._table(sec, "n_robots", list(t["train"]), list(t["test"]), "table1",
                    "Table I: generalization across team sizes")  # fmt: skip

    def table2(self, sec: Section) -> None:
        """Table II: trained at one target density, tested at several."""
        t = self.scale.table2
        train = t["train"] if isinstance(t["train"], list | tuple) else [t["train"]]
        self._table(sec, "density", list(train), list(t["test"]), "table2",
                    "Table II: generalization across target density")  # fmt: skip

    def dmp(self, sec: Section) -> None:
        """Fig. 6/7: Oracle + Expert, DMP + DG, DMP + D2CoPlan, and the three regimes."""
        from ...reuse import cache_root, run_or_reuse
        from .. import dmp as dmp_exp

        d = dict(self.scale.dmp)
        if not d.get("enabled", True):
            sec.body = "Not run at this scale (`report.dmp.enabled: false`)."
            return
        planner = self.planner(self.scale.train_n_robots)
        sec.reuse.append(planner.to_dict())
        ev = patched(group_option("evaluate", "dmp"), d.get("evaluate"), "report.dmp.evaluate")
        regime = group_option("regime", "frozen")
        c = with_checkpoint(
            self.base,
            planner.checkpoint,
            mapper=group_option("mapper", "dmp"),
            regime=regime,
            evaluate=ev,
        )
        regimes = {
            name: asdict(group_option("regime", name)) for name in ev.regimes
        }  # their values are part of the key: an edited regime file is a new experiment
        payload = {
            "world": world_of(c.world).to_dict(),
            "mapper": asdict(c.mapper),
            "planner": planner.key,
            "evaluate": asdict(ev),
            "regimes": regimes,
            "train": {"resume": c.train.resume},
            "seed": int(c.seed),
        }
        payload = strip_cache_dirs(payload)
        root = cache_root(c, self.opts.cache_dir)
        r = run_or_reuse(
            "dmp", payload, lambda folder: dmp_exp.run(c, folder), root, label="regimes"
        )
        log.info("%s", r.describe())
        self.reuses.append(r)
        sec.reuse.append(r.to_dict())
        res = r.metrics
        out = self.out / "dmp"
        out.mkdir(parents=True, exist_ok=True)
        for p in r.folder.rglob("*"):
            if p.is_file() and p.suffix in (".md", ".json", ".png", ".csv"):
                dst = out / p.relative_to(r.folder)
                dst.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(p, dst)
        table = (r.folder / "results.md").read_text()
        regime_res = res.get("regimes", {})
        cov = {k: v.get("coverage_dmp_d2coplan") for k, v in regime_res.items()}
        order = sorted(cov, key=lambda k: -(cov[k] or 0))
        fig6 = res.get("fig6", {})
        sec.numbers = {"fig6": fig6, "dmp_d2coplan_by_regime": cov}
        data = ev.data or asdict(regime.data)
        lines = [
            f"Moving targets; {data.get('n_scenes')} episodes of {data.get('n_robots')} robots "
            f"(60/20/20 split); regimes {list(ev.regimes)}; the pre-trained planner of separate and "
            f"frozen is the report's {self.scale.train_n_robots}-robot planner (key {planner.key}). "
            "Paper: DMP trained 2000 epochs on 5 scenes of 20 robots.",
            "",
            table.strip(),
            "",
            "| claim | paper | ours |",
            "|---|---|---|",
            "| DMP + D2CoPlan (frozen) covers more than DMP + DG (95 % interval above 0) | yes | "
            + yes_no(res.get("dmp_d2coplan_beats_dmp_dg"))
            + (
                f" ({fig6['dmp_d2coplan']:.1f} vs {fig6['dmp_dg']:.1f} targets)"
                if "dmp_d2coplan" in fig6 and "dmp_dg" in fig6
                else ""
            )
            + " |",
            "| frozen > separate > joint (each paired interval above 0) | yes | "
            + yes_no(res.get("frozen_beats_separate_beats_joint"))
            + "; "
            + ("ordering: " + " > ".join(order) if order else "-")
            + " |",
        ]
        sec.body = "\n".join(lines)
        for name in ("fig6_prediction_planning.png", "fig7_regimes.png"):
            if (r.folder / name).is_file():
                sec.figures.append(self.figure(r.folder / name, name))

    # -- assembling -------------------------------------------------------------------------

    def run_part(self, name: str, title: str, fn: Callable[[Section], None]) -> Section:
        """Run one part; an exception becomes the section's error instead of a gap."""
        sec = Section(name=name, title=title)
        t0 = time.perf_counter()
        try:
            fn(sec)
        except Exception as err:  # noqa: BLE001 - the report says what failed and goes on
            sec.error = f"{type(err).__name__}: {err}"
            sec.numbers["traceback"] = traceback.format_exc()[-4000:]
            log.exception("report part %s failed", name)
        sec.seconds = time.perf_counter() - t0
        return sec

"""The report's parts: each runs one experiment of the paper at the report's scale."""

from __future__ import annotations

import dataclasses
import logging
import shutil
import time
import traceback
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ...config.loader import patched
from ...evaluation import format_interval
from ...pipeline import cache_root, run_or_reuse, train_or_reuse, world_of
from ...pipeline.regime import static_data
from .. import dmp as dmp_exp
from ..generalization import evaluate_row, write_table
from .closed_loop_part import run_chain, run_closed_loop
from .options import (
    FIGURES,
    ReportConfig,
    ReportScaleConfig,
    base_config,
    compare_config,
    generalization_options,
    group_option,
)
from .scaling_part import run_scaling
from .util import Section, strip_cache_dirs, with_checkpoint, yes_no

if TYPE_CHECKING:
    from ...config.types import Config

log = logging.getLogger(__name__)


class Report:
    """Runs the parts and collects their sections (``run`` is the entry point)."""

    def __init__(self, config: Config, output_dir: Path) -> None:
        self.config, self.out = config, output_dir
        self.opts: ReportConfig = config.evaluate
        self.scale: ReportScaleConfig = (
            config.report if config.report is not None else ReportScaleConfig()
        )
        self.base = base_config(config, self.scale)
        self.compare = compare_config(config, self.scale)
        self.fig_dir = output_dir / FIGURES
        self.fig_dir.mkdir(parents=True, exist_ok=True)
        self.reuses: list[Any] = []

        self.cache_root = cache_root(self.base, self.opts.cache_dir)

    # -- helpers ----------------------------------------------------------------------------

    def models(self, part: str | None = None) -> list[tuple[str, Config]]:
        """``(label, base config)`` of every planner the part (any part: None) shows: the scale's,
        then ``report.compare``'s."""
        out = [(self.scale.label, self.base)]
        c = self.scale.compare
        if self.compare is not None and (part is None or part in c.get("parts", self.scale.parts)):
            out.append((str(c["label"]), self.compare))
        return out

    def planner(
        self, n_robots: int | None = None, density: float | None = None, base: Config | None = None
    ):
        """Train or reuse the planner of ``base`` (the scale's) at ``n_robots`` / ``density``."""

        r = train_or_reuse(self.at(n_robots, density, base), cache_dir=self.opts.cache_dir)
        log.info("%s", r.describe())
        self.reuses.append(r)
        return r

    def figure(self, src: str | Path, name: str) -> str:
        """Copy ``src`` into ``figures/name``; returns the path relative to the report."""
        dst = self.fig_dir / name
        shutil.copyfile(src, dst)
        return f"{FIGURES}/{name}"

    def at(
        self, n_robots: int | None = None, density: float | None = None, base: Config | None = None
    ) -> Config:
        """``base`` (the scale's) with the training team size and/or target density replaced."""
        c = self.base if base is None else base
        if n_robots is not None:
            c = dataclasses.replace(c, data=dataclasses.replace(c.data, n_robots=int(n_robots)))
        if density is not None:
            c = dataclasses.replace(c, world=dataclasses.replace(c.world, density=float(density)))
        return c

    def _gen_options(self, axis: str, test: list) -> Any:
        return generalization_options(self.scale, axis, test, self.opts.cache_dir)

    # -- parts ------------------------------------------------------------------------------

    def scaling(self, sec: Section) -> None:
        """Fig. 4/5: every planner of the report vs Expert, DG and Random over team sizes."""

        run_scaling(self, sec)

    def _table(self, sec: Section, axis: str, train: list, test: list, key: str, title: str):

        opts = self._gen_options(axis, test)
        sec.numbers = {"models": {}}
        for i, (label, base) in enumerate(self.models(key)):
            sub = key if i == 0 else f"{key}_{i}"  # output folder and figure name of this model
            rows = []
            for value in train:
                c = self.at(value, None, base) if axis == "n_robots" else self.at(None, value, base)
                c = dataclasses.replace(c, evaluate=opts)
                row = evaluate_row(c, self.out / sub / f"train_{value}", opts)
                rows.append(row)
                sec.reuse.append(row["reuse"])
                self.reuses.append(row["reuse"])
            table = write_table(rows, self.out / sub, title)
            nums = {k: table[k] for k in ("axis", "train", "test", "ratio", "dg_ratio")}
            if i == 0:
                sec.numbers.update(nums)
            sec.numbers["models"][label] = nums
            sec.body += self._table_body(label, rows, table, opts, with_dg=i == 0)
            sec.figures.append(self.figure(table["files"]["png"], f"{sub}.png"))

    @staticmethod
    def _table_body(label: str, rows: list, table: dict, opts: Any, with_dg: bool) -> str:
        scale = rows[0]["train_metrics"].get("scale") or {}
        fresh = scale.get("fresh_scenes_per_epoch")
        data = (
            f"{fresh} fresh scenes per epoch" if fresh else f"{scale.get('n_scenes', '?')} scenes"
        )
        cells = [v for r in table["ratio"] for v in r if v is not None]
        low = f"{100 * min(cells):.2f} %" if cells else "-"
        body = (
            f"**{label}**: cell = mean over {opts.trials} test scenes (paper: 1000) of its coverage "
            "/ Expert coverage, in %; the paper's value in parentheses. Planners trained on "
            f"{data} for {scale.get('epochs', '?')} epochs; lowest cell {low} (target: every "
            f"cell >= 93 %).\n\n{table['markdown']}\n"
        )
        if with_dg and table["dg_markdown"]:
            body += f"\nDG on the same test scenes, for reference:\n\n{table['dg_markdown']}\n"
        if table.get("vs_dg_markdown"):
            body += (
                f"\n{label} minus DG, points of the Expert's coverage, paired bootstrap 95 % "
                f"interval over the same scenes:\n\n{table['vs_dg_markdown']}\n"
            )
        return body + "\n"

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

    def closed_loop(self, sec: Section) -> None:
        """Closed loop: RL fine-tuning of the report's planner vs imitation, DG and the Expert."""

        run_closed_loop(self, sec)

    def dmp(self, sec: Section) -> None:
        """Fig. 6/7: Oracle + Expert, DMP + DG, DMP + D2CoPlan, and the three regimes."""
        d = dict(self.scale.dmp)
        if not d.get("enabled", True):
            sec.body = "Not run at this scale (`report.dmp.enabled: false`)."
            return
        sec.numbers = {"models": {}}
        for i, (label, base) in enumerate(self.models("dmp")):
            self._dmp_model(sec, d, label, base, i)

    def _dmp_model(self, sec: Section, d: dict, label: str, base: Config, i: int) -> None:
        """The regimes of one planner of the report (its pre-trained planner is that planner)."""

        regime = group_option("regime", "frozen")
        # the regimes' static planner: this planner with regime.static_data (no DAgger states)
        pbase = dataclasses.replace(base, data=static_data(base.data, regime.static_data))
        planner = self.planner(self.scale.train_n_robots, base=pbase)
        sec.reuse.append(planner.to_dict())
        ev = patched(group_option("evaluate", "dmp"), d.get("evaluate"), "report.dmp.evaluate")
        c = with_checkpoint(
            base,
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
        out = self.out / ("dmp" if i == 0 else f"dmp_{i}")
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
        nums = {"fig6": fig6, "dmp_d2coplan_by_regime": cov}
        if i == 0:
            sec.numbers.update(nums)
        sec.numbers["models"][label] = nums
        data = ev.data or asdict(regime.data)
        ci = res.get("dmp_d2coplan_minus_dmp_dg")
        lines = [
            f"**{label}**. Moving targets; {data.get('n_scenes')} episodes of "
            f"{data.get('n_robots')} robots (60/20/20 split); regimes {list(ev.regimes)}; the pre-trained planner of separate and "
            f"frozen is this {self.scale.train_n_robots}-robot planner with `regime.static_data` "
            f"{dict(regime.static_data)} (key {planner.key}). "
            "Paper: DMP trained 2000 epochs on 5 scenes of 20 robots.",
            "",
            table.strip(),
            "",
            "| claim | paper | ours |",
            "|---|---|---|",
            "| DMP + D2CoPlan (frozen) covers more than DMP + DG (95 % interval above 0) | yes | "
            + yes_no(res.get("dmp_d2coplan_beats_dmp_dg"))
            + (
                f" ({fig6['dmp_d2coplan']:.1f} vs {fig6['dmp_dg']:.1f} targets"
                + (f", difference {format_interval(ci, 2)}" if ci else "")
                + ")"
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
        sec.body += "\n".join(lines) + "\n\n"
        if i == 0:
            sec.body += run_chain(self, sec, r.folder, planner.checkpoint)
        for name in ("fig6_prediction_planning.png", "fig7_regimes.png"):
            if (r.folder / name).is_file():
                fig = name if i == 0 else name.replace(".png", f"_{i}.png")
                sec.figures.append(self.figure(r.folder / name, fig))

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

"""One reproduction report: ``python -m d2coplan.evaluate experiment=report [report=cpu|paper|tiny]``.

Runs every experiment of the paper at the scale of the ``report`` group (``conf/report/*.yaml``,
the top-level ``report`` node) and writes ``REPORT.md`` plus its figures (``figures/*.png``) and
``report.json`` (every number of the report) into the run dir:

* **scaling** -- Fig. 4/5, D2CoPlan vs Expert and DG over team sizes (:mod:`.scaling`);
* **table1** -- Table I, train x test team sizes (:mod:`.generalization`, the same row and table
  code as the ``experiment=generalization_robots`` multirun, run here in-process, one row per
  training team size, instead of as a nested Hydra sweep);
* **table2** -- Table II, trained at one target density, tested at several;
* **dmp** -- Fig. 6/7, map predictor + planner under the three regimes (:mod:`.dmp`).

Every learned planner comes from :func:`d2coplan.reuse.train_or_reuse` (one planner serves the
scaling experiment, Table I's 20-robot row, Table II and the DMP regimes' pre-trained planner), and
the DMP experiment from :func:`d2coplan.reuse.run_or_reuse`, so a second report with the same config
trains nothing; the report lists what it trained and what it reused. Evaluations always run anew.
A part that raises is reported as such in its section (the other parts still run).
``evaluate.docs_dir=docs`` also copies ``REPORT.md`` and ``figures/`` there.
"""

from __future__ import annotations

import json
import logging
import os
import platform
import shutil
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf

from ..configs import check_keys, config_dir, plain_dict, resolve_path, world_config
from ..io import atomic_write_text

log = logging.getLogger(__name__)

PARTS = ("scaling", "table1", "table2", "dmp")
REPORT_FILE = "REPORT.md"
FIGURES = "figures"


@dataclass
class ScaleOptions:
    """``conf/report/<scale>.yaml`` (package ``report``): how big every part runs."""

    scale: str = "cpu"  # name shown in the report
    note: str = ""  # one line on what this scale is for
    device: str | None = None  # overrides cfg.device (null: keep it)
    world: dict = field(default_factory=dict)  # merged onto cfg.world for every part
    planner: dict = field(default_factory=dict)  # merged onto cfg.planner
    data: dict = field(default_factory=dict)  # merged onto cfg.data (training scenes)
    train: dict = field(default_factory=dict)  # merged onto cfg.train (training schedule)
    train_n_robots: int = 20  # team size of the planner used by scaling, Table II and DMP
    scaling: dict = field(default_factory=dict)  # merged onto conf/evaluate/scaling.yaml
    generalization: dict = field(default_factory=dict)  # trials, batch_size, seed, baselines
    table1: dict = field(default_factory=lambda: {"train": [10, 20, 30], "test": [10, 20, 30]})
    table2: dict = field(default_factory=lambda: {"train": 0.15, "test": [0.05, 0.15, 0.25, 0.5]})
    dmp: dict = field(default_factory=lambda: {"enabled": True, "evaluate": {}})
    parts: list[str] = field(default_factory=lambda: list(PARTS))  # which parts run

    def __post_init__(self) -> None:
        bad = [p for p in self.parts if p not in PARTS]
        if bad:
            raise ValueError(f"report.parts has {bad}; allowed: {list(PARTS)}")


@dataclass
class ReportOptions:
    """``evaluate`` node of ``conf/experiment/report.yaml``."""

    kind: str = "report"
    report: ScaleOptions = field(default_factory=ScaleOptions)
    title: str = "D2CoPlan reproduction report"
    docs_dir: str | None = None  # also copy REPORT.md + figures/ here (relative: launch dir)
    cache_dir: str | None = None  # checkpoint cache root (null: data.cache_dir)


def options(node: Any, report: Any = None) -> ReportOptions:
    """:class:`ReportOptions` from the ``evaluate`` node and the top-level ``report`` scale node
    (unknown keys raise, naming them)."""
    d = plain_dict(node)
    check_keys(d, ReportOptions, "evaluate")
    scale = dict(d.pop("report", None) or {})
    if report is not None:
        scale = plain_dict(report)
    check_keys(scale, ScaleOptions, "report")
    return ReportOptions(report=ScaleOptions(**scale), **d)


def _copy(cfg: Any) -> DictConfig:
    node = cfg if isinstance(cfg, DictConfig) else OmegaConf.create(cfg)
    out = OmegaConf.create(OmegaConf.to_container(node, resolve=True))
    OmegaConf.set_struct(out, False)
    return out


def base_config(cfg: DictConfig, scale: ScaleOptions) -> DictConfig:
    """``cfg`` with the scale's world / planner / data / train merged in (no checkpoint)."""
    base = _copy(cfg)
    for key in ("world", "planner", "data", "train"):
        base[key] = OmegaConf.merge(base[key], getattr(scale, key))
    base.planner.checkpoint = None
    if scale.device is not None:
        base.device = scale.device
    base.data.n_robots = int(scale.train_n_robots)
    base.evaluate = {}
    return base


def _yaml_node(*parts: str) -> dict:
    node = OmegaConf.to_container(OmegaConf.load(config_dir().joinpath(*parts)), resolve=False)
    node.pop("defaults", None)
    return node


def machine_info() -> dict[str, Any]:
    """CPU model and cores, memory, torch / Python versions, GPU, load average."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    info: dict[str, Any] = {
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
        "cores_usable": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
    }
    try:
        info["load_avg_1m"] = round(os.getloadavg()[0], 2)
    except OSError:
        info["load_avg_1m"] = None
    try:
        pages, size = os.sysconf("SC_PHYS_PAGES"), os.sysconf("SC_PAGE_SIZE")
        info["memory_gib"] = round(pages * size / 2**30, 1)
    except (ValueError, OSError, AttributeError):
        info["memory_gib"] = None
    return info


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


class Report:
    """Runs the parts and collects their sections (``run`` is the entry point)."""

    def __init__(self, cfg: DictConfig, output_dir: Path, opts: ReportOptions) -> None:
        self.cfg, self.out, self.opts = cfg, output_dir, opts
        self.scale = opts.report
        self.base = base_config(cfg, self.scale)
        self.fig_dir = output_dir / FIGURES
        self.fig_dir.mkdir(parents=True, exist_ok=True)
        self.reuses: list[Any] = []

    # -- helpers ----------------------------------------------------------------------------

    def planner(self, n_robots: int | None = None, density: float | None = None):
        """Train or reuse the planner of the base config at ``n_robots`` / ``density``."""
        from ..reuse import train_or_reuse

        c = _copy(self.base)
        if n_robots is not None:
            c.data.n_robots = int(n_robots)
        if density is not None:
            c.world.density = float(density)
        r = train_or_reuse(c, cache_dir=self.opts.cache_dir)
        log.info("%s", r.describe())
        self.reuses.append(r)
        return r

    def figure(self, src: str | Path, name: str) -> str:
        """Copy ``src`` into ``figures/name``; returns the path relative to the report."""
        dst = self.fig_dir / name
        shutil.copyfile(src, dst)
        return f"{FIGURES}/{name}"

    def _gen_options(self, axis: str, test: list) -> Any:
        from .generalization import GeneralizationOptions

        g = dict(self.scale.generalization)
        check_keys(g, GeneralizationOptions, "report.generalization")
        g.update(axis=axis, test=list(test), cache_dir=self.opts.cache_dir)
        return GeneralizationOptions(**g)

    # -- parts ------------------------------------------------------------------------------

    def scaling(self, sec: Section) -> None:
        """Fig. 4/5: D2CoPlan vs Expert, DG and Random over team sizes."""
        from . import scaling

        r = self.planner(self.scale.train_n_robots)
        sec.reuse.append(r.to_dict())
        c = _copy(self.base)
        c.evaluate = OmegaConf.merge(_yaml_node("evaluate", "scaling.yaml"), self.scale.scaling)
        c.planner.checkpoint = str(r.checkpoint)
        res = scaling.run(c, self.out / "scaling")
        rows = res["rows"]
        sec.numbers = {"rows": rows, "checkpoint": str(r.checkpoint)}
        by = {(x["n_robots"], x["planner"]): x for x in rows}
        ns = sorted({x["n_robots"] for x in rows})
        ev = c.evaluate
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
        from .generalization import evaluate_row, write_table

        opts = self._gen_options(axis, test)
        rows = []
        for value in train:
            c = _copy(self.base)
            if axis == "n_robots":
                c.data.n_robots = int(value)
            else:
                c.world.density = float(value)
            c.evaluate = asdict(opts)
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
        from ..reuse import cache_root, run_or_reuse
        from . import dmp as dmp_exp

        d = dict(self.scale.dmp)
        if not d.get("enabled", True):
            sec.body = "Not run at this scale (`report.dmp.enabled: false`)."
            return
        planner = self.planner(self.scale.train_n_robots)
        sec.reuse.append(planner.to_dict())
        c = _copy(self.base)
        c.mapper = _yaml_node("mapper", "dmp.yaml")
        c.regime = _yaml_node("regime", "frozen.yaml")
        c.evaluate = OmegaConf.merge(
            _yaml_node("experiment", "dmp.yaml")["evaluate"], d.get("evaluate") or {}
        )
        c.planner.checkpoint = str(planner.checkpoint)
        regimes = {
            name: _yaml_node("regime", f"{name}.yaml") for name in c.evaluate.regimes
        }  # their text is part of the key: an edited regime file is a new experiment
        payload = {
            "world": world_config(c.world).to_dict(),
            "mapper": OmegaConf.to_container(c.mapper, resolve=True),
            "planner": planner.key,
            "evaluate": OmegaConf.to_container(c.evaluate, resolve=True),
            "regimes": regimes,
            "train": {k: c.train.get(k) for k in ("resume",)},
            "seed": int(c.seed),
        }
        payload = _strip_cache_dirs(payload)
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
        ev = c.evaluate
        data = ev.get("data") or c.regime.data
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
            "| DMP + D2CoPlan (frozen) covers more than DMP + DG | yes | "
            + _yes_no(res.get("dmp_d2coplan_beats_dmp_dg"))
            + (
                f" ({fig6['dmp_d2coplan']:.1f} vs {fig6['dmp_dg']:.1f} targets)"
                if "dmp_d2coplan" in fig6 and "dmp_dg" in fig6
                else ""
            )
            + " |",
            "| frozen is the best regime | yes | "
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


def _strip_cache_dirs(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _strip_cache_dirs(v) for k, v in x.items() if k != "cache_dir"}
    if isinstance(x, list):
        return [_strip_cache_dirs(v) for v in x]
    return x


def _yes_no(v: Any) -> str:
    return "-" if v is None else ("yes" if v else "no")


TITLES = {
    "scaling": "Scaling with team size (paper Fig. 4 and Fig. 5)",
    "table1": "Table I: generalization across team sizes",
    "table2": "Table II: generalization across target density",
    "dmp": "Prediction and planning (paper Fig. 6 and Fig. 7)",
}


def _scale_table(rep: Report, sections: list[Section]) -> str:
    b, s = rep.base, rep.scale
    g = rep._gen_options("n_robots", [1])
    sc = OmegaConf.merge(_yaml_node("evaluate", "scaling.yaml"), s.scaling)
    dmp_eval = dict(s.dmp.get("evaluate") or {})
    dmp_data = dmp_eval.get("data") or {}
    rows = [
        ("world", f"grid {b.world.grid}, step {b.world.step}, sensing range "
                  f"{b.world.sensing_range}, comm range {b.world.comm_range}", "grid 100, 20, 6, 20"),
        ("training scenes per planner", f"{b.data.n_scenes} (60/20/20 split)", "40 000"),
        ("epochs", f"{b.train.epochs}", "1 500"),
        ("planner", f"encoder {b.planner.encoder.kind} {list(b.planner.encoder.channels)}, GNN "
                    f"{list(b.planner.gnn.features)}", "full [4, 8, 16], GNN [512, 128]"),
        ("scaling: team sizes x trials", f"{list(sc.n_robots)} x {sc.trials}", "4...50 x 1000"),
        ("Tables I/II: trials per cell", f"{g.trials}", "1000"),
        ("DMP episodes", f"{dmp_data.get('n_scenes', 'regime default')}", "5 training scenes"),
        ("device", f"{b.device}", "GPU"),
    ]  # fmt: skip
    lines = ["| | this run | paper |", "|---|---|---|"]
    lines += [f"| {a} | {v} | {p} |" for a, v, p in rows]
    return "\n".join(lines)


def render(rep: Report, sections: list[Section], machine: dict[str, Any], wall_s: float) -> str:
    """The markdown of ``REPORT.md``."""
    s = rep.scale
    earlier = {}
    for r in rep.reuses:
        d = r if isinstance(r, dict) else r.to_dict()
        if d["reused"]:
            earlier.setdefault(d["key"], float(d["trained_s"]))
    trained_now = {
        (r if isinstance(r, dict) else r.to_dict())["key"]
        for r in rep.reuses
        if not (r if isinstance(r, dict) else r.to_dict())["reused"]
    }
    before = sum(v for k, v in earlier.items() if k not in trained_now)
    extra = (
        f" (plus {before / 60:.1f} min spent earlier training the reused models)" if before else ""
    )
    out = [
        f"# {rep.opts.title}",
        "",
        f"Scale **{s.scale}**" + (f": {s.note}" if s.note else "") + ".",
        f"Command: `{' '.join(['python -m d2coplan.evaluate', *_overrides()])}`  ",
        f"Written {time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}; total wall time "
        f"**{wall_s / 60:.1f} min** ({wall_s:.0f} s){extra}.",
        "",
        "Every number below comes from this command: evaluations always run now; trained models "
        "come from the checkpoint cache when their config was trained before (listed under "
        "*Trained and reused models*). Paper numbers are from the paper's text, tables and SPEC.md.",
        "",
        "## Scale",
        "",
        _scale_table(rep, sections),
        "",
        "## Machine",
        "",
        "| | |",
        "|---|---|",
    ]
    out += [f"| {k} | {v} |" for k, v in machine.items()]
    out += ["", "## Wall time per part", "", "| part | s | status |", "|---|---|---|"]
    for sec in sections:
        out.append(f"| {sec.name} | {sec.seconds:.0f} | {'FAILED' if sec.error else 'ok'} |")
    for sec in sections:
        out += ["", f"## {sec.title}", ""]
        if sec.error:
            out += [
                f"**This part did not run to the end:** `{sec.error}`",
                "",
                "<details><summary>traceback</summary>",
                "",
                "```",
                sec.numbers.get("traceback", "").strip(),
                "```",
                "",
                "</details>",
            ]
            if sec.body:
                out += ["", sec.body]
        else:
            out.append(sec.body)
        for f in sec.figures:
            out += ["", f"![{Path(f).stem}]({f})"]
        out += ["", f"_Wall time: {sec.seconds:.0f} s._"]
    out += ["", "## Trained and reused models", ""]
    seen: dict[str, dict[str, Any]] = {}
    for r in rep.reuses:
        d = r if isinstance(r, dict) else r.to_dict()
        seen.setdefault(d["key"], d)
        seen[d["key"]]["reused"] = seen[d["key"]]["reused"] and d["reused"]
    out += ["| what | key | this run | trained in (s) | folder |", "|---|---|---|---|---|"]
    for d in seen.values():
        out.append(
            f"| {d['kind']} {d.get('label', '')} | `{d['key']}` | "
            f"{'reused' if d['reused'] else 'trained'} | {float(d['trained_s']):.0f} | "
            f"`{d['folder']}` |"
        )
    n_new = sum(not d["reused"] for d in seen.values())
    out += ["", f"Trained now: {n_new}; reused: {len(seen) - n_new}.", ""]
    return "\n".join(out)


def _overrides() -> list[str]:
    try:
        from hydra.core.hydra_config import HydraConfig

        return list(HydraConfig.get().overrides.task)
    except (ValueError, ImportError):
        return sys.argv[1:]


def run(cfg: DictConfig, output_dir: str | Path) -> dict[str, Any]:
    """Run every part, write ``REPORT.md``, ``report.json`` and ``figures/`` into ``output_dir``."""
    t0 = time.perf_counter()
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    opts = options(cfg.evaluate, cfg.get("report") if "report" in cfg else None)
    machine = machine_info()
    rep = Report(cfg, output_dir, opts)
    sections = [
        rep.run_part(name, TITLES[name], getattr(rep, name))
        for name in PARTS
        if name in opts.report.parts
    ]
    wall = time.perf_counter() - t0
    text = render(rep, sections, machine, wall)
    atomic_write_text(text, output_dir / REPORT_FILE)
    reuse = [r if isinstance(r, dict) else r.to_dict() for r in rep.reuses]
    result = {
        "scale": asdict(opts.report),
        "machine": machine,
        "wall_s": wall,
        "sections": {
            s.name: {
                "error": s.error,
                "seconds": s.seconds,
                "figures": s.figures,
                "numbers": s.numbers,
                "reuse": s.reuse,
            }
            for s in sections
        },
        "reuse": reuse,
        "trained_now": sorted({r["key"] for r in reuse if not r["reused"]}),
        "report": str(output_dir / REPORT_FILE),
    }
    atomic_write_text(
        json.dumps(result, indent=2, sort_keys=True, default=str) + "\n", output_dir / "report.json"
    )
    if opts.docs_dir:
        docs = resolve_path(opts.docs_dir)
        docs.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(output_dir / REPORT_FILE, docs / REPORT_FILE)
        (docs / FIGURES).mkdir(exist_ok=True)
        for f in (output_dir / FIGURES).glob("*.png"):
            shutil.copyfile(f, docs / FIGURES / f.name)
        result["docs"] = str(docs / REPORT_FILE)
    n_new = len(result["trained_now"])
    print(
        f"{REPORT_FILE}: {output_dir / REPORT_FILE} ({wall:.0f} s; trained {n_new} model(s), "
        f"reused {len({r['key'] for r in reuse}) - n_new})",
        flush=True,
    )
    for s in sections:
        print(f"  {s.name}: {'FAILED ' + s.error if s.error else 'ok'} ({s.seconds:.0f} s)")
    return result


__all__ = ["ReportOptions", "ScaleOptions", "machine_info", "options", "run"]

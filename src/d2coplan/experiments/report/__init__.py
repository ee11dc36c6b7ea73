"""One reproduction report: ``python -m d2coplan.evaluate experiment=report [report=cpu|paper|tiny]``.

Runs every experiment of the paper at the scale of the ``report`` group (``conf/report/*.yaml``,
the top-level ``report`` node) and writes ``REPORT.md`` plus its figures (``figures/*.png``) and
``report.json`` (every number of the report) into the run dir:

* **scaling** -- Fig. 4/5, D2CoPlan vs Expert and DG over team sizes
  (:mod:`~d2coplan.experiments.scaling`);
* **table1** -- Table I, train x test team sizes (:mod:`~d2coplan.experiments.generalization`,
  the same row and table code as the ``experiment=generalization_robots`` multirun, run here
  in-process, one row per training team size, instead of as a nested Hydra sweep);
* **table2** -- Table II, trained at one target density, tested at several;
* **dmp** -- Fig. 6/7, map predictor + planner under the three regimes
  (:mod:`~d2coplan.experiments.dmp`);
* **closed_loop** -- the report's planner fine-tuned by RL (cached like a model) and every planner
  in closed loop (:mod:`~d2coplan.experiments.closed_loop`): table and coverage-over-time plot.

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
import shutil
import time
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ...files import atomic_write_text
from ...paths import resolve_path
from .options import FIGURES, PARTS, REPORT_FILE, ReportConfig, ReportScaleConfig, ScaleOptions
from .parts import Report, Section
from .render import TITLES, render
from .util import machine_info

if TYPE_CHECKING:
    from ...config.types import Config

log = logging.getLogger(__name__)


def run(config: Config, output_dir: str | Path) -> dict[str, Any]:
    """Run every part, write ``REPORT.md``, ``report.json`` and ``figures/`` into ``output_dir``."""
    t0 = time.perf_counter()
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    machine = machine_info()
    rep = Report(config, output_dir)
    opts = rep.opts
    sections = [
        rep.run_part(name, TITLES[name], getattr(rep, name))
        for name in PARTS
        if name in rep.scale.parts
    ]
    wall = time.perf_counter() - t0
    text = render(rep, sections, machine, wall)
    atomic_write_text(text, output_dir / REPORT_FILE)
    reuse = [r if isinstance(r, dict) else r.to_dict() for r in rep.reuses]
    result = {
        "scale": asdict(rep.scale),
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


__all__ = [
    "ReportConfig",
    "ReportScaleConfig",
    "ScaleOptions",
    "Section",
    "machine_info",
    "run",
]

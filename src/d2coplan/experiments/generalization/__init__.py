"""The paper's Table I and Table II: D2CoPlan trained on one setting, tested on others.

``python -m d2coplan.evaluate experiment=generalization_robots`` (Table I) and
``experiment=generalization_density`` (Table II) are Hydra multiruns. Each job runs :func:`run`
(:mod:`.rows`: train or reuse the job's planner, score one row, write ``row.json``); the
:class:`GeneralizationTable` callback (:mod:`.table`) assembles the rows of the sweep into
``table.md``, ``table.csv`` and ``table.png`` when the multirun ends.
"""

from __future__ import annotations

from .rows import (
    AXES,
    BASELINES,
    GeneralizationConfig,
    GeneralizationOptions,
    evaluate_cell,
    evaluate_row,
    run,
    train_value,
)
from .table import (
    PAPER,
    ROW_FILE,
    GeneralizationTable,
    baseline_table,
    collect_rows,
    csv_text,
    grid_values,
    heatmap,
    markdown_table,
    paper_value,
    write_table,
)

__all__ = [
    "AXES",
    "BASELINES",
    "PAPER",
    "ROW_FILE",
    "GeneralizationConfig",
    "GeneralizationOptions",
    "GeneralizationTable",
    "baseline_table",
    "collect_rows",
    "csv_text",
    "evaluate_cell",
    "evaluate_row",
    "grid_values",
    "heatmap",
    "markdown_table",
    "paper_value",
    "run",
    "train_value",
    "write_table",
]

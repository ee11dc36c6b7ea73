"""The generalization table: every job's ``row.json`` -> ``table.md``, ``table.csv``, ``table.png``.

:class:`GeneralizationTable` is the Hydra callback of the ``experiment=generalization_*``
multiruns (``on_multirun_end``); :func:`write_table` is what it and the report call.
"""

from __future__ import annotations

import csv
import io
import json
import logging
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from ...evaluation import format_interval
from ...files import atomic_write_text
from ...paths import resolve_path

log = logging.getLogger(__name__)

ROW_FILE = "row.json"

PAPER: dict[str, dict[float, dict[float, float]]] = {
    # Table I: train (row) x test (column) robots, % of Expert coverage
    "n_robots": {
        10: {10: 93.95, 20: 91.12, 30: 89.71},
        20: {10: 94.38, 20: 93.17, 30: 92.60},
        30: {10: 93.25, 20: 93.47, 30: 93.73},
    },
    # Table II: trained at 15 % target density, tested at 5 / 15 / 25 / 50 %
    "density": {0.15: {0.05: 91.40, 0.15: 93.20, 0.25: 93.46, 0.5: 93.46}},
}
"""The paper's values (its Tables I and II), in percent."""


def _fmt(axis: str, v: float) -> str:
    return f"{int(v)}" if axis == "n_robots" else f"{100 * float(v):g} %"


def collect_rows(folder: str | Path) -> list[dict[str, Any]]:
    """Every ``row.json`` under ``folder`` (one per job), sorted by the training value."""
    rows = [json.loads(p.read_text()) for p in sorted(Path(folder).rglob(ROW_FILE))]
    axes = {r["axis"] for r in rows}
    if len(axes) > 1:
        raise ValueError(f"rows under {folder} mix axes {sorted(axes)}")
    return sorted(rows, key=lambda r: float(r["train"]))


def _columns(rows: list[dict[str, Any]]) -> list[float]:
    cols: list[float] = []
    for r in rows:
        for c in r["cells"]:
            if c["test"] not in cols:
                cols.append(c["test"])
    return sorted(cols)


def _cell(row: dict[str, Any], test: float, key: str = "ratio") -> Any:
    for c in row["cells"]:
        if float(c["test"]) == float(test):
            return c.get(key)
    return None


def paper_value(axis: str, train: float, test: float) -> float | None:
    """The paper's percentage for (train, test), or ``None`` when the paper has no such cell."""
    for tr, cols in PAPER.get(axis, {}).items():
        if abs(float(tr) - float(train)) < 1e-9:
            for te, v in cols.items():
                if abs(float(te) - float(test)) < 1e-9:
                    return v
    return None


def grid_values(rows: list[dict[str, Any]], key: str = "ratio") -> list[list[float | None]]:
    """``[train row][test column]`` matrix of ``key`` (``ratio``: D2CoPlan / Expert)."""
    cols = _columns(rows)
    return [[_cell(r, t, key) for t in cols] for r in rows]


def markdown_table(rows: list[dict[str, Any]], with_paper: bool = True) -> str:
    """Train (rows) x test (columns), ``ours % (paper %)`` of Expert coverage."""
    if not rows:
        return "(no rows)"
    axis = rows[0]["axis"]
    cols = _columns(rows)
    name = "robots" if axis == "n_robots" else "density"
    head = f"| train \\ test {name} | " + " | ".join(_fmt(axis, c) for c in cols) + " |"
    lines = [head, "|---" * (len(cols) + 1) + "|"]
    for r in rows:
        cells = []
        for t in cols:
            v = _cell(r, t)
            p = paper_value(axis, r["train"], t) if with_paper else None
            s = "-" if v is None else f"{100 * v:.2f}"
            if p is not None:
                s += f" ({p:.2f})"
            cells.append(s)
        lines.append(f"| {_fmt(axis, r['train'])} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def baseline_table(rows: list[dict[str, Any]], baseline: str = "dg") -> str:
    """Same layout as :func:`markdown_table` for a baseline's ratio (no paper values)."""
    if not rows or not any(f"{baseline}_ratio" in c for r in rows for c in r["cells"]):
        return ""
    axis = rows[0]["axis"]
    cols = _columns(rows)
    lines = ["| test | " + " | ".join(_fmt(axis, c) for c in cols) + " |"]
    lines.append("|---" * (len(cols) + 1) + "|")
    # a baseline is not trained, so one row: the first row that has it
    r = next(r for r in rows if any(f"{baseline}_ratio" in c for c in r["cells"]))
    vals = [_cell(r, t, f"{baseline}_ratio") for t in cols]
    lines.append(
        f"| {baseline.upper()} / Expert | "
        + " | ".join("-" if v is None else f"{100 * v:.2f}" for v in vals)
        + " |"
    )
    return "\n".join(lines)


def interval_table(rows: list[dict[str, Any]], baseline: str = "dg") -> str:
    """D2CoPlan minus ``baseline`` per cell, in points of the Expert's, with its paired 95 % interval."""
    key = f"minus_{baseline}"
    if not rows or not any(key in c for r in rows for c in r["cells"]):
        return ""
    axis = rows[0]["axis"]
    cols = _columns(rows)
    lines = ["| train \\ test | " + " | ".join(_fmt(axis, c) for c in cols) + " |"]
    lines.append("|---" * (len(cols) + 1) + "|")
    for r in rows:
        cells = []
        for t in cols:
            iv = _cell(r, t, key)
            cells.append("-" if iv is None else format_interval(iv, 2))
        lines.append(f"| {_fmt(axis, r['train'])} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def csv_text(rows: list[dict[str, Any]]) -> str:
    """One line per cell: train, test, ours, paper, Expert and D2CoPlan mean coverage, trials."""
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(
        ["axis", "train", "test", "ratio", "paper_percent", "dg_ratio", "expert_mean",
         "d2coplan_mean", "trials"]
    )  # fmt: skip
    for r in rows:
        for c in sorted(r["cells"], key=lambda c: float(c["test"])):
            w.writerow(
                [r["axis"], r["train"], c["test"], f"{c['ratio']:.6f}",
                 paper_value(r["axis"], r["train"], c["test"]), c.get("dg_ratio"),
                 f"{c['expert_mean']:.3f}", f"{c['d2coplan_mean']:.3f}", c["trials"]]
            )  # fmt: skip
    return buf.getvalue()


def heatmap(rows: list[dict[str, Any]], path: str | Path, title: str = "") -> Path:
    """PNG heatmap of ours (% of Expert); each cell also shows the paper's value."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    axis = rows[0]["axis"]
    cols = _columns(rows)
    vals = [[float("nan") if v is None else 100 * v for v in r] for r in grid_values(rows)]
    fig = Figure(figsize=(1.6 * len(cols) + 2.2, 1.0 * len(rows) + 1.6))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    im = ax.imshow(vals, cmap="viridis", vmin=min(80.0, *(v for r in vals for v in r if v == v)),
                   vmax=100.0, aspect="auto")  # fmt: skip
    for i, r in enumerate(rows):
        for j, t in enumerate(cols):
            v = vals[i][j]
            p = paper_value(axis, r["train"], t)
            text = "-" if v != v else f"{v:.1f}"
            if p is not None:
                text += f"\n(paper {p:.1f})"
            ax.text(j, i, text, ha="center", va="center", color="white", fontsize=9)
    ax.set_xticks(range(len(cols)), [_fmt(axis, c) for c in cols])
    ax.set_yticks(range(len(rows)), [_fmt(axis, r["train"]) for r in rows])
    name = "robots" if axis == "n_robots" else "target density"
    ax.set_xlabel(f"test {name}")
    ax.set_ylabel(f"train {name}")
    ax.set_title(title or f"D2CoPlan coverage, % of Expert (train x test {name})")
    fig.colorbar(im, ax=ax, label="% of Expert")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    return path


def write_table(
    rows: list[dict[str, Any]], output_dir: str | Path, title: str = ""
) -> dict[str, Any]:
    """``table.md``, ``table.csv``, ``table.png`` (and ``table.json``) in ``output_dir``."""
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    if not rows:
        raise ValueError(f"no {ROW_FILE} found for the table in {output_dir}")
    axis = rows[0]["axis"]
    md = markdown_table(rows)
    dg = baseline_table(rows, "dg")
    trials = sorted({c["trials"] for r in rows for c in r["cells"]})
    body = (
        f"# {title or 'Generalization'}\n\n"
        f"Cell: mean over {trials} test scenes of D2CoPlan coverage / Expert coverage, in %; "
        "the paper's value in parentheses.\n\n"
        f"{md}\n"
    )
    if dg:
        body += f"\nDG on the same test scenes (not trained):\n\n{dg}\n"
    vs_dg = interval_table(rows, "dg")
    if vs_dg:
        body += (
            "\nD2CoPlan minus DG, points of the Expert's coverage, paired bootstrap 95 % interval "
            f"over the same scenes:\n\n{vs_dg}\n"
        )
    files = {
        "markdown": output_dir / "table.md",
        "csv": output_dir / "table.csv",
        "json": output_dir / "table.json",
    }
    atomic_write_text(body, files["markdown"])
    atomic_write_text(csv_text(rows), files["csv"])
    summary = {
        "axis": axis,
        "train": [r["train"] for r in rows],
        "test": _columns(rows),
        "ratio": grid_values(rows),
        "dg_ratio": grid_values(rows, "dg_ratio"),
        "reuse": [r["reuse"] for r in rows],
    }
    atomic_write_text(json.dumps(summary, indent=2, default=str) + "\n", files["json"])
    files["png"] = heatmap(rows, output_dir / "table.png", title)
    return {"markdown": md, "dg_markdown": dg, "vs_dg_markdown": vs_dg, "files": {k: str(v) for k, v in files.items()},
            **summary}  # fmt: skip


class GeneralizationTable(Callback):
    """Hydra callback: assemble the rows of a sweep into one table when the multirun ends."""

    def __init__(self, title: str = "") -> None:
        self.title = title

    def _assemble(self, folder: Path) -> None:
        rows = collect_rows(folder)
        if not rows:
            log.error("no %s under %s: every job failed?", ROW_FILE, folder)
            return
        out = write_table(rows, folder, self.title)
        print(f"\n{self.title}\n{out['markdown']}\n", flush=True)
        if out["dg_markdown"]:
            print(out["dg_markdown"], flush=True)
        print(f"table: {out['files']['markdown']} {out['files']['png']}", flush=True)

    # Hydra's callback API hands over its composed config: only the folder (a string) is read
    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        """Read every job's ``row.json`` under ``hydra.sweep.dir`` and write the table there."""
        self._assemble(resolve_path(str(config.hydra.sweep.dir)))

    def on_run_end(self, config: DictConfig, **kwargs: Any) -> None:
        """A single run (``hydra.mode=RUN``): the one-row table in the run dir."""
        self._assemble(Path(str(config.hydra.runtime.output_dir)))

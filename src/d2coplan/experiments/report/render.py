"""Rendering ``REPORT.md``: the scale, the machine, every section, the trained and reused models."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

from .options import scaling_options
from .parts import Report, Section

TITLES = {
    "scaling": "Scaling with team size (paper Fig. 4 and Fig. 5)",
    "table1": "Table I: generalization across team sizes",
    "table2": "Table II: generalization across target density",
    "dmp": "Prediction and planning (paper Fig. 6 and Fig. 7)",
    "closed_loop": "Closed loop: RL fine-tuning (the paper's next step)",
}


def _scale_table(rep: Report, sections: list[Section]) -> str:
    b, s = rep.base, rep.scale
    g = rep._gen_options("n_robots", [1])
    sc = scaling_options(s)
    dmp_eval = dict(s.dmp.get("evaluate") or {})
    dmp_data = dmp_eval.get("data") or {}
    rows = [
        (
            "world",
            f"grid {b.world.grid}, step {b.world.step}, sensing range "
            f"{b.world.sensing_range}, comm range {b.world.comm_range}",
            "grid 100, 20, 6, 20",
        ),
    ]
    for label, m in rep.models():
        fresh = getattr(m.data, "fresh_per_epoch", None)
        data = f"{m.data.n_scenes} cached scenes (60/20/20 split)"
        data += f", {fresh} fresh scenes per epoch" if fresh else ""
        enc = m.planner.encoder
        rows += [
            (f"{label}: planner", f"encoder {str(enc._target_).rsplit('.', 1)[-1]}"
             + (f" {list(enc.channels)}" if getattr(enc, "channels", None) else "")
             + f", GNN {list(m.planner.gnn.features)} ({_layer(m)})",
             "full [4, 8, 16], GNN [512, 128]"),
            (f"{label}: training", f"{data}; {m.train.epochs} epochs of batch {m.train.batch_size}",
             "40 000 scenes x 1 500 epochs"),
        ]  # fmt: skip
    rows += [
        ("scaling: team sizes x trials", f"{list(sc.n_robots)} x {sc.trials}", "4...50 x 1000"),
        ("Tables I/II: trials per cell", f"{g.trials}", "1000"),
        ("DMP episodes", f"{dmp_data.get('n_scenes', 'regime default')}", "5 training scenes"),
        ("device", f"{b.device}", "GPU"),
    ]  # fmt: skip
    lines = ["| | this run | paper |", "|---|---|---|"]
    lines += [f"| {a} | {v} | {p} |" for a, v, p in rows]
    return "\n".join(lines)


def _layer(config: Any) -> str:
    """The graph layer's class name of a config's planner."""
    layer = getattr(config.planner.gnn, "layer", None)
    target = getattr(layer, "_target_", None) or "GraphFilter"
    return str(target).rsplit(".", 1)[-1]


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
        "*Trained and reused models*). Paper numbers are from the paper's text and tables.",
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
            f"`{_relative(d['folder'], rep.cache_root)}` |"
        )
    n_new = sum(not d["reused"] for d in seen.values())
    out += ["", f"Trained now: {n_new}; reused: {len(seen) - n_new}.", ""]
    return "\n".join(out)


def _relative(folder: str, root: Path | None) -> str:
    """``folder`` relative to the cache root (no absolute paths of the machine in the report)."""
    try:
        return str(Path(folder).resolve().relative_to(Path(root).resolve())) if root else folder
    except ValueError:
        return Path(folder).name


def _overrides() -> list[str]:
    """The command's overrides, absolute paths made machine-independent (:func:`portable`)."""
    try:
        from hydra.core.hydra_config import HydraConfig

        task = list(HydraConfig.get().overrides.task)
    except (ValueError, ImportError):
        task = sys.argv[1:]
    return [portable(o) for o in task]


def portable(override: str, cwd: str | Path | None = None) -> str:
    """``key=/abs/path`` as the path relative to ``cwd`` (the launch directory) when it lies
    inside it, else as ``key=<path>/<its last name>``; any other override unchanged."""
    key, eq, value = override.partition("=")
    if not eq or not Path(value).is_absolute():
        return override
    try:
        return f"{key}={Path(value).relative_to(Path(cwd or Path.cwd()))}"
    except ValueError:
        return f"{key}=<path>/{Path(value).name}"

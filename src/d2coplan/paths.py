"""Where things are: the Hydra configs (``conf/`` inside the package) and the names of the files a
run folder holds (spelled here only)."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

PACKAGED_CONFIG_DIR = Path(__file__).resolve().parent / "conf"
"""The config tree installed with the package (mirrors the code tree)."""

#: ``$D2COPLAN_CONFIG_DIR`` when set (a folder used instead of the packaged one), else the package's.
#: That folder is trusted code: the ``_target_`` classes its YAML names are imported and called.
CONFIG_DIR = Path(os.environ.get("D2COPLAN_CONFIG_DIR", PACKAGED_CONFIG_DIR))

PLANNER_FILE = "planner.pt"  # the trained planner (best validation weights) of a run
DMP_FILE = "dmp.pt"  # a regime run's map predictor
BEST_FILE = "best.pt"  # the trainer's best-validation state (resumable)
LAST_FILE = "last.pt"  # the trainer's latest state (resume=true continues from it)
RL_PLANNER_FILE = "rl_planner.pt"  # the RL-fine-tuned network of python -m d2coplan.rl
METRICS_FILE = "metrics.json"  # what a run measured
PER_SCENE_FILE = "coverage_per_scene.json"  # a regime run's per-scene coverage
CURVE_FILE = "learning_curve.png"  # an RL run's learning curve
RUN_NOTES_FILE = "CHECKPOINTS.md"  # which file of a run folder is for what (:func:`run_notes`)

#: What each file of a run folder is for, in the order :func:`run_notes` lists them.
RUN_FILES: dict[str, str] = {
    PLANNER_FILE: "the trained planner (best validation weights): use this one, e.g. "
    "`planner.checkpoint=<this folder>` in `python -m d2coplan.evaluate`, `d2coplan.export` and "
    "`d2coplan.rl` (`checkpoint=`), or `LearnedPlanner.from_checkpoint`",
    DMP_FILE: "the trained map predictor (DMP); `evaluate.dmp_checkpoint=` and `d2coplan.rl` "
    "(read from the run folder with `checkpoint=<this folder>`)",
    RL_PLANNER_FILE: "the RL-fine-tuned network: `evaluate.rl_checkpoint=` of "
    "`experiment=closed_loop`",
    BEST_FILE: "the trainer's own copy of the best-validation weights (state dict + epoch); "
    "the same weights as planner.pt, kept for the trainer, not needed to use the planner",
    LAST_FILE: "the whole training state after the last finished epoch or iteration (weights, "
    "optimiser, schedule, random state): only for continuing the run with `resume=true` "
    "(`train.resume=true` for `d2coplan.train`) and `hydra.run.dir=<this folder>`",
    METRICS_FILE: "what the run measured (its keys are listed in docs/guide.md, Run folders)",
    PER_SCENE_FILE: "per-episode coverage of each planner on the test episodes",
    CURVE_FILE: "the RL learning curve",
    "logs": "the logger's scalars: logs/scalars/<name>.csv, a header row `step,<name>` then one "
    "row per epoch (or iteration)",
}


def run_notes(folder: str | os.PathLike) -> str:
    """The text of ``CHECKPOINTS.md`` for ``folder``: one line per :data:`RUN_FILES` entry present."""
    folder = Path(folder)
    lines = ["# What the files of this run folder are for", ""]
    lines += [
        f"- `{name}`: {what}." for name, what in RUN_FILES.items() if (folder / name).exists()
    ]
    return "\n".join(lines) + "\n"


PRETRAINED = "pretrained"
"""``planner.checkpoint=pretrained``: the default recipe's planner shipped with the package."""

PRETRAINED_FILE = Path(__file__).resolve().parent / "weights" / "default_planner.pt"
"""The shipped planner (``scripts/make_pretrained.py`` regenerates it and its SHA-256)."""


def pretrained_planner() -> Path:
    """The shipped default planner's ``planner.pt``, its SHA-256 checked against the shipped one."""
    digest = hashlib.sha256(PRETRAINED_FILE.read_bytes()).hexdigest()
    want = PRETRAINED_FILE.with_suffix(".sha256").read_text().strip()
    if digest != want:
        raise ValueError(
            f"{PRETRAINED_FILE}: SHA-256 {digest} is not the shipped {want}; reinstall d2coplan "
            "or regenerate it with scripts/make_pretrained.py"
        )
    return PRETRAINED_FILE


def resolve_checkpoint(path: str | os.PathLike | None) -> Path | None:
    """A checkpoint path as :func:`resolve_path` resolves it, ``pretrained`` as the shipped
    default planner (:func:`pretrained_planner`)."""
    if path is not None and str(path) == PRETRAINED:
        return pretrained_planner()
    return resolve_path(path)


def resolve_path(path: str | os.PathLike | None) -> Path | None:
    """Absolute path of ``path``, relative to the launch directory (never Hydra's run dir)."""
    if path is None:
        return None
    try:
        from hydra.utils import to_absolute_path

        return Path(to_absolute_path(str(path)))
    except ValueError:  # Hydra not initialised: relative to the process cwd
        return Path(path).resolve()

"""Old public import paths keep working: each facade names the very object of its new home."""

from __future__ import annotations

import ast
import importlib

import pytest

FACADES: list[tuple[str, str, str, str]] = [
    # (old module, old name, new module, new name)
    ("d2coplan.io", "atomic_write_json", "d2coplan.files", "atomic_write_json"),
    ("d2coplan.io", "clean_orphans", "d2coplan.files", "clean_orphans"),
    ("d2coplan.reuse", "train_or_reuse", "d2coplan.pipeline.cache", "train_or_reuse"),
    ("d2coplan.reuse", "run_or_reuse", "d2coplan.pipeline.cache", "run_or_reuse"),
    ("d2coplan.reuse", "planner_key", "d2coplan.pipeline.cache", "planner_key"),
    ("d2coplan.reuse", "cache_root", "d2coplan.pipeline.cache", "cache_root"),
    ("d2coplan.reuse", "Reuse", "d2coplan.pipeline.cache", "Reuse"),
    ("d2coplan.pipeline", "train_planner", "d2coplan.pipeline.planner", "train_planner"),
    ("d2coplan.pipeline", "run_regime", "d2coplan.pipeline.regime", "run_regime"),
    ("d2coplan.pipeline", "load_planner", "d2coplan.planners", "load_planner"),
    ("d2coplan.pipeline", "world_of", "d2coplan.pipeline.planner", "world_of"),
    ("d2coplan.configs", "Config", "d2coplan.config.types", "Config"),
    ("d2coplan.configs", "DataSchema", "d2coplan.config.types", "DataConfig"),
    ("d2coplan.configs", "WorldSchema", "d2coplan.world", "WorldConfig"),
    ("d2coplan.configs", "register_configs", "d2coplan.config.store", "register_configs"),
    ("d2coplan.configs", "config_dir", "d2coplan.config.store", "config_dir"),
    ("d2coplan.hydra_config", "load", "d2coplan.config.loader", "load"),
    ("d2coplan.hydra_config", "compose_config", "d2coplan.config.loader", "compose_config"),
    ("d2coplan.hydra_config", "patched", "d2coplan.config.loader", "patched"),
    ("d2coplan.hydra_config", "override", "d2coplan.config.loader", "override"),
    ("d2coplan.hydra_config", "world_config", "d2coplan.config.loader", "world_config"),
    ("d2coplan.data", "scenes_to_batch", "d2coplan.batch", "scenes_to_batch"),
    ("d2coplan.data", "graph_batch", "d2coplan.batch", "graph_batch"),
    ("d2coplan.evaluation", "paired_bootstrap", "d2coplan.evaluation.scoring", "paired_bootstrap"),
    ("d2coplan.evaluation", "score_test", "d2coplan.evaluation.scoring", "score_test"),
    ("d2coplan.planners.base", "D2CoPlanSchema", "d2coplan.planners.base", "D2CoPlanConfig"),
    ("d2coplan.planners.base", "GNNSchema", "d2coplan.planners.base", "GNNConfig"),
    (
        "d2coplan.planners.base",
        "ClassicalPlannerSchema",
        "d2coplan.planners.base",
        "ClassicalPlannerConfig",
    ),
    (
        "d2coplan.experiments.rollout",
        "RolloutOptions",
        "d2coplan.experiments.rollout",
        "RolloutConfig",
    ),
    (
        "d2coplan.experiments.closed_loop",
        "ClosedLoopOptions",
        "d2coplan.experiments.closed_loop",
        "ClosedLoopConfig",
    ),
    (
        "d2coplan.experiments.dmp",
        "DMPExperimentOptions",
        "d2coplan.experiments.dmp",
        "DMPExperimentConfig",
    ),
    (
        "d2coplan.experiments.generalization",
        "GeneralizationOptions",
        "d2coplan.experiments.generalization",
        "GeneralizationConfig",
    ),
    (
        "d2coplan.experiments.report",
        "ScaleOptions",
        "d2coplan.experiments.report",
        "ReportScaleConfig",
    ),
]


@pytest.mark.parametrize(("old", "name", "new", "new_name"), FACADES)
def test_old_import_path_names_the_same_object(
    old: str, name: str, new: str, new_name: str
) -> None:
    obj = getattr(importlib.import_module(old), name)
    assert obj is getattr(importlib.import_module(new), new_name)


def test_the_facade_list_sees_every_facade_module() -> None:
    """A module whose docstring calls it a public facade is listed above (its names stay tested)."""
    from test_layers import SRC, module_files

    facades = {
        m
        for m, f in module_files(SRC).items()
        if "public facade" in (ast.get_docstring(ast.parse(f.read_text())) or "")
    }
    assert facades == {"d2coplan.io", "d2coplan.reuse"}
    assert facades <= {old for old, *_ in FACADES}

"""One registry type for every kind: the same shape, one lookup, every experiment's planners from
``make_planner``."""

from __future__ import annotations

import ast
import dataclasses

import pytest

from d2coplan.experiments import EXPERIMENTS
from d2coplan.mappers import MAPPERS
from d2coplan.nn.configs import EDGE_CONFIGS, ENCODER_CONFIGS, LAYER_CONFIGS
from d2coplan.planners import PLANNERS, make_planner
from d2coplan.regimes import REGIMES
from d2coplan.registry import Entry, Registry
from d2coplan.world import WorldConfig

REGISTRIES = {
    "planner": PLANNERS,
    "planner/encoder": ENCODER_CONFIGS,
    "planner/gnn/layer": LAYER_CONFIGS,
    "planner/gnn/edges": EDGE_CONFIGS,
    "mapper": MAPPERS,
    "regime": REGIMES,
    "evaluate": EXPERIMENTS,
}


@pytest.mark.parametrize("group", sorted(REGISTRIES))
def test_every_registry_has_the_one_shape(group: str) -> None:
    reg = REGISTRIES[group]
    assert type(reg) is Registry and len(reg) > 0
    for name, entry in reg.items():
        assert type(entry) is Entry, name
        assert entry.config is None or dataclasses.is_dataclass(entry.config), name
        assert reg.lookup(name) is entry


@pytest.mark.parametrize("group", sorted(REGISTRIES))
def test_every_lookup_names_the_allowed_values(group: str) -> None:
    reg = REGISTRIES[group]
    with pytest.raises(ValueError, match=r"unknown .*'no_such_thing'; allowed: \[") as err:
        reg.lookup("no_such_thing")
    assert all(name in str(err.value) for name in reg)


@pytest.mark.parametrize("group", sorted(REGISTRIES))
def test_every_schema_is_stored_under_its_group(group: str) -> None:
    from d2coplan.configs import schemas

    stored = schemas()
    for (g, name), cls in REGISTRIES[group].schemas(group).items():
        assert g == group and stored[(g, name)] is cls


def test_register_and_unregister_a_users_entry() -> None:
    reg = Registry("widget", {"a": Entry(None, len)})
    reg.register("b", None, str, shiny=True)
    assert reg.lookup("b").build is str and reg["b"].shiny is True
    with pytest.raises(AttributeError, match="dull"):
        _ = reg["b"].dull
    reg.unregister("b")
    assert sorted(reg) == ["a"]
    with pytest.raises(ValueError, match="name"):
        reg.register("", None, str)


def test_aliases_resolve_with_a_warning() -> None:
    with pytest.warns(DeprecationWarning, match="alias"):
        assert PLANNERS.lookup("gnn") is PLANNERS["d2coplan"]


@pytest.mark.parametrize("name", ["expert", "dg", "random"])
def test_make_planner_builds_the_registered_planner(name: str) -> None:
    import torch

    from d2coplan.world import sample_scenes

    world = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=12.0)
    scenes = sample_scenes(world, 3, 5, torch.Generator().manual_seed(0))
    a = make_planner(name, world, seed=4)(scenes)
    b = PLANNERS[name].build(world, seed=4)(scenes)
    assert a.shape == (3, 5) and torch.equal(a, b)


PLANNER_CLASSES = {"Expert", "DecentralizedGreedy", "RandomPlanner", "LearnedPlanner", "expert_ref"}


def test_every_experiment_builds_its_planners_through_make_planner() -> None:
    """Outside ``planners/`` (and ``data/``, which labels scenes with the Expert's own engine
    options, and ``deploy/``, whose team check wraps the network it has just exported) no module
    constructs a planner class itself: experiments, scoring, RL and the env
    helpers all go through :func:`make_planner`, so a registered planner works everywhere."""
    from test_layers import SRC

    direct = []
    for f in sorted(SRC.rglob("*.py")):
        rel = f.relative_to(SRC).as_posix()
        if rel.startswith(("planners/", "data/", "deploy/")):
            continue
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Call):
                fn = node.func
                name = fn.attr if isinstance(fn, ast.Attribute) else getattr(fn, "id", "")
                owner = fn.value if isinstance(fn, ast.Attribute) else None
                if name in PLANNER_CLASSES or (
                    name == "from_checkpoint" and getattr(owner, "id", "") == "LearnedPlanner"
                ):
                    direct.append(f"{rel}:{node.lineno} {name}")
    assert direct == []

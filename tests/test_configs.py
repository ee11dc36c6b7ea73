"""The Hydra config tree: every option composes, typos and wrong types fail, both build paths agree."""

from __future__ import annotations

import dataclasses
import os
import re
from pathlib import Path

import pytest
import torch
from hydra import compose
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

from d2coplan.configs import WorldSchema, config_dir, register_configs, schema_options
from d2coplan.hydra_config import load, world_config
from d2coplan.pipeline import build_model
from d2coplan.world import WorldConfig

CONF = config_dir()
PRIMARY = {p.stem for p in CONF.glob("*.yaml")}  # config.yaml and other primary configs
register_configs()


def _group_options() -> list[tuple[str, str]]:
    """(group, option) for every YAML under a group folder of conf/ (hydra/ included)."""
    out = []
    for root, _, files in os.walk(CONF, followlinks=True):
        for f in files:
            rel = (Path(root) / f).relative_to(CONF)
            if f.endswith(".yaml") and len(rel.parts) >= 2:
                out.append(("/".join(rel.parts[:-1]), rel.stem))
    return sorted(out)


OPTIONS = _group_options()
EXPERIMENTS = sorted(o for g, o in OPTIONS if g == "experiment")


def _compose(overrides=(), hydra_cfg=False):
    return compose("config", overrides=list(overrides), return_hydra_config=hydra_cfg)


def test_tree_has_the_required_options():
    have = set(OPTIONS)
    for need in [
        ("world", "paper"),
        ("planner", "d2coplan"),
        ("planner", "gnn"),
        ("planner/encoder", "crop"),
        ("planner/encoder", "full"),
        ("planner", "expert"),
        ("planner", "dg"),
        ("planner", "random"),
        ("mapper", "oracle"),
        ("data", "small"),
        ("data", "paper"),
        ("train", "small"),
        ("train", "paper"),
        ("evaluate", "scaling"),
        ("experiment", "paper"),
        ("hydra/sweeper", "optuna_val"),
        *[("planner/gnn/layer", k) for k in ("graph_filter", "tag", "gcn", "gat", "sage")],
    ]:
        assert need in have, f"missing conf/{need[0]}/{need[1]}.yaml"


@pytest.mark.parametrize(("group", "option"), OPTIONS, ids=[f"{g}={o}" for g, o in OPTIONS])
def test_every_option_composes(hydra_conf, group, option):
    override = f"{group}={option}"
    try:
        cfg = _compose([override], hydra_cfg=group.startswith("hydra"))
    except ConfigCompositionException as err:
        # a group that only an experiment puts in the defaults list (e.g. report, under
        # experiment=report) is composed in the context of the experiment that lists it
        if "No match in the defaults list" not in str(err):
            raise
        for exp in EXPERIMENTS:
            try:
                cfg = _compose([f"experiment={exp}", override])
                break
            except ConfigCompositionException as err2:
                if "No match in the defaults list" not in str(err2):
                    raise
        else:
            raise
    if group.startswith("hydra"):
        return
    OmegaConf.to_container(cfg, resolve=True)  # every interpolation resolves
    top = group.split("/")[0]
    if top in ("world", "planner", "data", "train", "evaluate", "mapper"):
        assert top in cfg


def test_defaults_list_is_the_table_of_contents(hydra_conf):
    cfg = _compose()
    assert cfg.planner.name == "d2coplan" and cfg.mapper.name == "oracle"
    assert cfg.planner.encoder._target_ == "d2coplan.nn.CountEncoder"  # the default recipe
    assert cfg.planner.gnn.edges._target_ == "d2coplan.nn.PairOverlaps"
    assert cfg.evaluate.kind == "scaling"
    assert cfg.planner.gnn.layer._target_ == "d2coplan.nn.GreedyConv"
    assert cfg.planner.gnn.layer._partial_ is True
    paper = _compose(["experiment=paper"]).planner
    assert paper.gnn.layer._target_ == "d2coplan.nn.GraphFilter" and paper.gnn.edges is None
    assert paper.encoder._target_ == "d2coplan.nn.FullMapEncoder"
    assert list(paper.gnn.features) == [512, 128]
    assert {"seed", "device"} <= set(cfg)


def test_user_commands_of_the_brief(hydra_conf):
    cfg = _compose(
        ["planner.gnn.k_hops=2", "planner.gnn.layer._target_=torch_geometric.nn.GATConv"]
    )
    assert cfg.planner.gnn.k_hops == 2
    assert cfg.planner.gnn.layer._target_ == "torch_geometric.nn.GATConv"
    cfg = _compose(["planner/gnn/layer=gat"])
    assert cfg.planner.gnn.layer._target_ == "torch_geometric.nn.GATConv"
    assert cfg.planner.gnn.layer.heads == 1


def test_experiment_paper_sets_the_paper_scale(hydra_conf):
    cfg = _compose(["experiment=paper"])
    assert cfg.data.n_scenes == 40000 and cfg.train.epochs == 1500
    assert cfg.train.batch_size == 64 and cfg.train.lr == pytest.approx(5e-3)
    assert cfg.evaluate.trials == 1000


def test_optuna_preset_minimises_the_returned_metric(hydra_conf):
    cfg = _compose(["hydra/sweeper=optuna_val"], hydra_cfg=True)
    sw = cfg.hydra.sweeper
    assert "OptunaSweeper" in sw._target_
    assert str(sw.direction) in ("minimize", "Direction.minimize")
    assert "train.lr" in sw.params


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("world.gird=3", "gird"),
        ("train.epoch=3", "epoch"),
        ("planner.gnn.k_hop=2", "k_hop"),
        ("evaluate.trails=3", "trails"),
        ("data.n_scene=3", "n_scene"),
    ],
)
def test_unknown_key_fails_naming_it(hydra_conf, override, key):
    with pytest.raises(ConfigCompositionException) as err:
        _compose([override])
    text = f"{err.value} {err.value.__cause__}"
    assert key in text


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("world.grid=abc", "world.grid"),
        ("train.lr=fast", "train.lr"),
        ("planner.gnn.features=[a,b]", "planner.gnn.features"),
        ("evaluate.trials=many", "evaluate.trials"),
        ("train.resume=maybe", "train.resume"),
    ],
)
def test_wrong_type_fails_naming_the_key(hydra_conf, override, key):
    with pytest.raises(ConfigCompositionException) as err:
        _compose([override])
    assert key in f"{err.value} {err.value.__cause__}"


def test_world_schema_mirrors_world_config():
    schema = {f.name: f for f in dataclasses.fields(WorldSchema)}
    config = {f.name: f for f in dataclasses.fields(WorldConfig) if f.name != "extra"}
    assert set(schema) == set(config)
    plain = WorldConfig().to_dict()
    assert OmegaConf.to_container(OmegaConf.structured(WorldSchema)) == plain


def test_hydra_and_plain_constructor_give_the_same_world(hydra_conf):
    assert world_config(_compose().world) == WorldConfig()
    cfg = _compose(["world.comm_range=30", "world.sigmas=[10,20]", "world.graph_shift=symmetric"])
    expected = WorldConfig(comm_range=30.0, sigmas=(10.0, 20.0), graph_shift="symmetric")
    assert world_config(cfg.world) == expected
    assert world_config(expected.to_dict()) == expected
    with pytest.raises(TypeError, match="gird"):
        world_config({**expected.to_dict(), "gird": 3})


def test_train_options_follow_the_config(hydra_conf):
    run = load(_compose(["train=paper", "seed=7"]))
    opts = run.train
    assert (opts.epochs, opts.lr, opts.weight_decay, opts.lr_min, run.seed) == (
        1500,
        5e-3,
        1e-5,
        1e-6,
        7,
    )


LAYERS = sorted(o for g, o in OPTIONS if g == "planner/gnn/layer")


@pytest.mark.parametrize("layer", LAYERS)
def test_every_layer_option_builds_a_working_d2coplan(hydra_conf, layer):
    from d2coplan.data import scenes_to_batch
    from d2coplan.nn import D2CoPlan
    from d2coplan.world import sample_scenes

    cfg = _compose(
        [
            f"planner/gnn/layer={layer}",
            "planner.gnn.features=[8,4]",
            "planner/encoder=crop",
            "planner.encoder.channels=[2,2,2]",
            "planner.gnn.k_hops=2",
        ]
    )
    run = load(cfg)
    world = world_config(run.world)
    model = build_model(run.planner, world).eval()
    assert isinstance(model, D2CoPlan)
    scenes = sample_scenes(world, 2, 5, torch.Generator().manual_seed(0))
    logits = model(scenes_to_batch(world, scenes))
    assert logits.shape == (10, 5) and torch.isfinite(logits).all()


OWNED = [
    "config.yaml",
    "world/paper.yaml",
    "planner/d2coplan.yaml",
    "planner/gnn.yaml",
    "planner/encoder/crop.yaml",
    "planner/encoder/full.yaml",
    "mapper/dmp.yaml",
    *[f"regime/{k}.yaml" for k in ("separate", "joint", "frozen")],
    *[f"evaluate/{k}.yaml" for k in ("rollout", "generalization", "dmp", "report")],
    "planner/expert.yaml",
    "planner/dg.yaml",
    "planner/random.yaml",
    "mapper/oracle.yaml",
    "data/small.yaml",
    "data/paper.yaml",
    "train/small.yaml",
    "train/paper.yaml",
    "evaluate/scaling.yaml",
    "experiment/paper.yaml",
    "hydra/sweeper/optuna_val.yaml",
    *[f"planner/gnn/layer/{k}.yaml" for k in ("graph_filter", "tag", "gcn", "gat", "sage")],
]


@pytest.mark.parametrize("name", OWNED)
def test_every_key_has_a_comment(name):
    key = re.compile(r"^\s*[\w./]+:\s*\S")  # a key with an inline value
    block = re.compile(r"^\s*[\w./]+:\s*$")  # a key opening a block
    lines = (CONF / name).read_text().splitlines()
    for i, line in enumerate(lines):
        if line.lstrip().startswith(("#", "- ")) or not line.strip():
            continue
        if key.match(line) or block.match(line):
            if line.strip() == "defaults:":
                continue
            commented = "#" in line or (i > 0 and lines[i - 1].lstrip().startswith("#"))
            assert commented, f"conf/{name}:{i + 1} has no comment: {line!r}"


def test_schema_entries_are_not_user_options():
    assert all(o not in schema_options() for _, o in OPTIONS)
    assert "config" in PRIMARY
    assert Path(CONF / "config.yaml").is_file()


def _registries() -> dict[str, set[str]]:
    from d2coplan.experiments import EXPERIMENTS
    from d2coplan.mappers import MAPPERS
    from d2coplan.nn.configs import EDGE_CONFIGS, ENCODER_CONFIGS, LAYER_CONFIGS
    from d2coplan.planners import PLANNERS
    from d2coplan.regimes import REGIMES

    planners = {k for k, e in PLANNERS.items() if e.config is not None} | set(PLANNERS.aliases)
    return {
        "planner": planners,
        "planner/encoder": set(ENCODER_CONFIGS),
        "planner/gnn/layer": set(LAYER_CONFIGS),
        "planner/gnn/edges": set(EDGE_CONFIGS),
        "mapper": set(MAPPERS),
        "regime": set(REGIMES),
        "evaluate": set(EXPERIMENTS),
    }


@pytest.mark.parametrize("group", sorted(_registries()))
def test_every_registry_equals_its_yaml_folder(group):
    """A registered component without a YAML (or a YAML without a registry entry) fails here."""
    assert {o for g, o in OPTIONS if g == group} == _registries()[group]


@pytest.mark.parametrize(("group", "option"), OPTIONS, ids=[f"{g}={o}" for g, o in OPTIONS])
def test_every_option_opts_into_a_schema(group, option):
    """Every YAML of a group (but presets and Hydra's own) names a ConfigStore schema first."""
    if group.split("/")[0] in ("experiment", "hydra") or (group, option) == ("planner", "gnn"):
        return
    text = (CONF / group / f"{option}.yaml").read_text()
    first = re.search(r"defaults:\n\s+- (\w+)", text)
    assert first and first.group(1) in schema_options(), f"{group}/{option}.yaml names no schema"


@pytest.mark.parametrize(
    "override",
    [
        "regime.action_train.lr=abc",
        "mapper.threshold=abc",
        "planner.encoder.channels=[a]",
        "evaluate.seed=x",
    ],
)
def test_ill_typed_value_in_any_group_fails_at_composition(hydra_conf, override):
    extra = (
        ["mapper=dmp", "regime=frozen"] if override.split(".")[0] in ("regime", "mapper") else []
    )
    with pytest.raises(ConfigCompositionException):
        _compose([*extra, override])


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("train.lr=inf", "train.lr=inf"),
        ("train.batch_size=-4", "train.batch_size=-4"),
        ("train.lr_min=-0.01", "train.lr_min=-0.01"),
        ("train.batch_size=0", "train.batch_size=0"),
        ("train.eval_batch_size=0", "train.eval_batch_size=0"),
        ("train.comm_drop=1.0", "train.comm_drop=1.0 is out of range; allowed: [0, 1)"),
        ("planner.gnn.features=[0]", "planner.gnn.features"),
        ("data.n_scenes=2", "data.n_scenes=2"),
        ("evaluate.batch_size=0", "evaluate.batch_size=0"),
    ],
)
def test_values_that_cannot_train_are_refused_when_loaded(hydra_conf, override, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        load(_compose([override]))


def test_gnn_is_an_alias_of_d2coplan(hydra_conf):
    assert OmegaConf.to_container(_compose(["planner=gnn"]).planner) == OmegaConf.to_container(
        _compose(["planner=d2coplan"]).planner
    )


ENCODERS = sorted(o for g, o in OPTIONS if g == "planner/encoder")


@pytest.mark.parametrize("encoder", ENCODERS)
def test_every_encoder_option_builds_a_working_checkpointable_permutation_equivariant_d2coplan(
    hydra_conf, encoder, tmp_path
):
    """A new encoder YAML gets these checks for free: shape, gradient, robot permutation,
    checkpoint round trip."""
    from d2coplan.data import scenes_to_batch
    from d2coplan.nn import load_model, save_checkpoint
    from d2coplan.world import sample_scenes

    run = load(_compose([f"planner/encoder={encoder}", "planner.gnn.features=[8,4]", *[
        "world.grid=40", "world.step=8", "world.sensing_range=3", "world.comm_range=12"]]))  # fmt: skip
    world = world_config(run.world)
    torch.manual_seed(0)
    model = build_model(run.planner, world)
    scenes = sample_scenes(world, 2, 5, torch.Generator().manual_seed(1))
    logits = model.train()(scenes_to_batch(world, scenes))
    assert logits.shape == (10, 5) and torch.isfinite(logits).all()
    logits.sum().backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in model.parameters())
    model.eval()
    perm = torch.tensor([3, 0, 4, 1, 2])
    permuted = scenes.clone()
    permuted.robots[0] = scenes.robots[0, perm]
    ref = model(scenes_to_batch(world, scenes)).view(2, 5, 5)
    out = model(scenes_to_batch(world, permuted)).view(2, 5, 5)
    torch.testing.assert_close(out[0], ref[0, perm], rtol=1e-4, atol=1e-5)
    path = save_checkpoint(tmp_path / "m.pt", model, {"world": world.to_dict()})
    loaded, _ = load_model(path)
    assert torch.equal(loaded(scenes_to_batch(world, scenes)), ref.view(10, 5))

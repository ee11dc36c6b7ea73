"""The README's commands for users' own layers and sweeps, run as real subprocesses."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from conftest import TINY_TRAIN, TINY_WORLD

ROOT = Path(__file__).resolve().parents[1]
TINY = [*TINY_WORLD, *TINY_TRAIN, "train.eval_trials=6"]


def _train(
    *overrides: str, tmp: Path, pythonpath: str | None = None, flags: tuple[str, ...] = ()
) -> subprocess.CompletedProcess:
    env = dict(os.environ, HYDRA_FULL_ERROR="1")
    if pythonpath:
        env["PYTHONPATH"] = pythonpath + os.pathsep + env.get("PYTHONPATH", "")
    cmd = [
        sys.executable,
        "-m",
        "d2coplan.train",
        *flags,
        *TINY,
        f"data.cache_dir={tmp / 'cache'}",
        *overrides,
    ]
    return subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)


def test_custom_layer_example_trains_from_the_command_line(tmp_path: Path) -> None:
    run = tmp_path / "run"
    proc = _train(
        "hydra.searchpath=[file://examples/custom_layer/conf]",
        "planner/gnn/layer=my_layer",
        f"hydra.run.dir={run}",
        tmp=tmp_path,
        pythonpath="examples/custom_layer",
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    metrics = json.loads((run / "metrics.json").read_text())
    assert 0 <= metrics["test_accuracy"] <= 1
    from d2coplan.nn import read_checkpoint

    ckpt = read_checkpoint(metrics["checkpoint"], "planner")
    assert ckpt["spec"]["layer"]["_target_"] == "my_layer.MyLayer"


def test_custom_layer_readme_one_liner_trains_from_the_default_config(tmp_path: Path) -> None:
    """The README's no-YAML command: ``planner.gnn.layer._target_=my_layer.MyLayer`` on the
    default (greedy) layer option, whose edge_dim/hidden MyLayer does not take."""
    run = tmp_path / "run"
    proc = _train(
        "planner.gnn.layer._target_=my_layer.MyLayer",
        f"hydra.run.dir={run}",
        tmp=tmp_path,
        pythonpath="examples/custom_layer",
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    from d2coplan.nn import read_checkpoint

    metrics = json.loads((run / "metrics.json").read_text())
    spec = read_checkpoint(metrics["checkpoint"], "planner")["spec"]["layer"]
    assert spec == {"_target_": "my_layer.MyLayer", "aggr": "sum"}


def test_multirun_over_k_hops_writes_one_dir_per_job(tmp_path: Path) -> None:
    sweep = tmp_path / "sweep"
    proc = _train(
        "planner.gnn.k_hops=1,2", f"hydra.sweep.dir={sweep}", tmp=tmp_path, flags=("--multirun",)
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    dirs = sorted(p.name for p in sweep.iterdir() if (p / "metrics.json").is_file())
    assert dirs == ["0", "1"]
    hops = [(sweep / d / ".hydra" / "overrides.yaml").read_text() for d in dirs]
    assert "planner.gnn.k_hops=1" in hops[0] and "planner.gnn.k_hops=2" in hops[1]


TINY_REGIME = [
    "regime.data.n_scenes=10",
    "regime.data.n_robots=4",
    "regime.pretrain.epochs=1",
    "regime.pretrain.batch_size=6",
    "regime.map_train.epochs=1",
    "regime.map_train.batch_size=6",
    "regime.action_train.epochs=1",
    "regime.action_train.batch_size=6",
    "train.logger=none",
]


def test_custom_regime_example_trains_from_the_command_line(tmp_path: Path) -> None:
    run = tmp_path / "run"
    proc = _train(
        "mapper=dmp",
        "hydra.searchpath=[file://examples/custom_regime/conf]",
        "regime=map_then_action",
        *TINY_REGIME,
        f"hydra.run.dir={run}",
        tmp=tmp_path,
        pythonpath="examples/custom_regime",
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["regime"] == "map_then_action"
    assert set(metrics["stages"]) == {"pretrain", "map_train", "action_train"}
    assert metrics["coverage_oracle_expert"] > 0
    # a misspelt stage key of the user's schema-less YAML is refused when it is typed
    bad = _train(
        "mapper=dmp",
        "hydra.searchpath=[file://examples/custom_regime/conf]",
        "regime=map_then_action",
        "+regime.map_train.epocs=3",
        f"hydra.run.dir={tmp_path / 'bad'}",
        tmp=tmp_path,
        pythonpath="examples/custom_regime",
    )
    assert bad.returncode != 0 and "epocs" in bad.stderr


def test_custom_mapper_example_composes_and_plans(tmp_path: Path, monkeypatch) -> None:
    import torch
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from d2coplan.configs import config_dir, register_configs
    from d2coplan.hydra_config import load
    from d2coplan.mappers import MAPPERS, MappedPlanner, OracleMapper, build
    from d2coplan.planners import DecentralizedGreedy, Expert, RandomPlanner
    from d2coplan.world import WorldConfig, coverage
    from d2coplan.world.motion import sample_episodes

    monkeypatch.syspath_prepend(str(ROOT / "examples" / "custom_mapper"))
    register_configs()
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(str(config_dir()), version_base="1.3"):
            cfg = compose(
                "config",
                overrides=[
                    f"hydra.searchpath=[file://{ROOT / 'examples/custom_mapper/conf'}]",
                    "mapper=last_seen",
                ],
            )
        run = load(cfg)
        assert type(run.mapper).__name__ == "LastSeenConfig"
        world = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=12.0, moving=True)
        mapper = build(run.mapper, world)
        episodes = sample_episodes(world, 8, 5, torch.Generator().manual_seed(0))
        truth = episodes.next_scenes
        got = coverage(
            world, truth, MappedPlanner(mapper, DecentralizedGreedy(world), world)(episodes)
        )
        rnd = coverage(world, truth, RandomPlanner(world, seed=0)(truth))
        best = coverage(
            world, truth, MappedPlanner(OracleMapper(world), Expert(world), world)(episodes)
        )
        assert got.float().mean() > rnd.float().mean()
        assert got.float().mean() <= best.float().mean() * 1.05
    finally:
        MAPPERS.unregister("last_seen")
        GlobalHydra.instance().clear()


def test_custom_mapper_example_trains_through_a_regime_and_is_scored(
    tmp_path: Path, monkeypatch
) -> None:
    """``mapper=last_seen regime=frozen``: the static planner (trained, cached), the user's mapper
    built by its registry entry, and the regime's scores, equal to the same compositions
    recomputed here on the same test episodes."""
    from d2coplan.data import load_or_generate_moving
    from d2coplan.mappers import MAPPERS, MappedPlanner
    from d2coplan.planners import load_planner, make_planner
    from d2coplan.world import WorldConfig, coverage

    run = tmp_path / "run"
    proc = _train(
        "mapper=last_seen",
        "hydra.searchpath=[file://examples/custom_mapper/conf]",
        "regime=frozen",
        *[o for o in TINY_REGIME if "map_train" not in o],
        f"hydra.run.dir={run}",
        tmp=tmp_path,
        pythonpath="examples/custom_mapper",
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    m = json.loads((run / "metrics.json").read_text())
    assert m["regime"] == "frozen" and m["pretrained_planner"]["source"] == "static"
    assert not (run / "dmp.pt").exists() and (run / "planner.pt").is_file()
    assert "action_train" not in m["stages"]  # a mapper without parameters learns nothing
    assert m["map_iou"] is None  # nan (written as null): no learned map to score

    monkeypatch.syspath_prepend(str(ROOT / "examples" / "custom_mapper"))
    try:
        from last_seen import LastSeenMapper

        world = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=12.0, moving=True)
        data, _, hit = load_or_generate_moving(world, 10, 4, 0, cache_dir=tmp_path / "cache")
        assert hit  # the very episodes the run scored
        ep = data.episodes(data.split("test"))
        planner = load_planner(run / "planner.pt", world)
        mapper = LastSeenMapper(world)
        want = {
            "dmp_dg": MappedPlanner(mapper, make_planner("dg", world), world)(ep),
            "dmp_d2coplan": MappedPlanner(mapper, planner, world)(ep),
        }
    finally:
        MAPPERS.unregister("last_seen")
    per = json.loads((run / "coverage_per_scene.json").read_text())
    for name, acts in want.items():
        assert per[name] == coverage(world, ep.next_scenes, acts).tolist(), name
    assert all(a <= b for a, b in zip(per["dmp_dg"], per["oracle_expert"], strict=True)) or (
        m["coverage_dmp_dg"] <= m["coverage_oracle_expert"]
    )

"""The shipped default planner: loadable as ``pretrained``, current with the default config, and
better than Random and level with DG on seeded one-step scenes."""

from __future__ import annotations

import pytest
import torch

from d2coplan.hydra_config import compose_config
from d2coplan.nn.checkpoint import load_model
from d2coplan.paths import PRETRAINED_FILE, pretrained_planner, resolve_checkpoint
from d2coplan.pipeline import build_model
from d2coplan.planners import LearnedPlanner, make_planner, planner_file
from d2coplan.world import WorldConfig, coverage, sample_scenes


def test_the_shipped_planner_is_the_default_configs() -> None:
    """A change of the default planner config without regenerating the weights fails here."""
    model, extra = load_model(pretrained_planner())
    default = compose_config([])
    world = WorldConfig.from_dict(extra["world"])
    assert world == default.world
    assert model.spec == build_model(default.planner, default.world).spec


def test_pretrained_resolves_everywhere_and_is_checksummed(tmp_path, monkeypatch) -> None:
    assert resolve_checkpoint("pretrained") == PRETRAINED_FILE == planner_file("pretrained")
    assert make_planner("d2coplan", WorldConfig(), checkpoint="pretrained") is not None
    fake = tmp_path / "default_planner.pt"
    fake.write_bytes(PRETRAINED_FILE.read_bytes()[:-1] + b"x")
    fake.with_suffix(".sha256").write_text(PRETRAINED_FILE.with_suffix(".sha256").read_text())
    monkeypatch.setattr("d2coplan.paths.PRETRAINED_FILE", fake)
    with pytest.raises(ValueError, match="SHA-256"):
        pretrained_planner()


def test_the_shipped_planner_covers_like_dg_on_seeded_scenes() -> None:
    """On 64 seeded paper-world scenes (a stream the training never saw): well above Random and
    no worse than DG by more than half a point of the Expert's coverage."""
    world = WorldConfig()
    scenes = sample_scenes(world, 64, 20, torch.Generator().manual_seed(20261216))
    learned = LearnedPlanner.from_checkpoint("pretrained", world)
    cov = {
        name: coverage(world, scenes, p(scenes)).double()
        for name, p in {
            "expert": make_planner("expert", world),
            "dg": make_planner("dg", world),
            "random": make_planner("random", world, seed=0),
            "d2coplan": learned,
        }.items()
    }
    ratio = {k: float((v / cov["expert"]).mean()) for k, v in cov.items()}
    assert ratio["d2coplan"] > ratio["random"] + 0.1
    assert ratio["d2coplan"] >= ratio["dg"] - 0.005, ratio

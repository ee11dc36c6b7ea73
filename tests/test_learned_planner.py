"""LearnedPlanner: the planner protocol over a D2CoPlan network and its checkpoints."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from d2coplan.nn import D2CoPlan, save_checkpoint
from d2coplan.planners.learned import LearnedPlanner
from d2coplan.world import N_ACTIONS, WorldConfig, sample_scenes

CONFIG = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=12.0)
KW = {"grid": 40, "step": 8, "sensing_range": 3, "gnn_features": (32, 16)}


pytestmark = pytest.mark.usefixtures("one_thread")


def scenes(n_scenes: int = 3, n_robots: int = 5, seed: int = 0):
    return sample_scenes(CONFIG, n_scenes, n_robots, torch.Generator().manual_seed(seed))


def test_actions_are_argmax_of_logits_in_eval_mode() -> None:
    torch.manual_seed(0)
    model = D2CoPlan(**KW).train()
    planner = LearnedPlanner(model, CONFIG)
    s = scenes()
    actions = planner(s)
    assert actions.dtype == torch.long and actions.shape == (3, 5)
    assert int(actions.min()) >= 0 and int(actions.max()) < N_ACTIONS
    logits = planner.logits(s)
    assert logits.shape == (3, 5, N_ACTIONS) and not logits.requires_grad
    assert torch.equal(actions, logits.argmax(-1))
    assert not model.training  # eval mode: dropout off, so calls are deterministic
    assert torch.equal(planner(s), actions)
    # each scene is planned on its own: planning scene 1 alone gives the same actions
    assert torch.equal(planner(s[1:2]), actions[1:2])


def test_from_checkpoint_reproduces_actions(tmp_path: Path) -> None:
    torch.manual_seed(1)
    model = D2CoPlan(**KW, layer="torch_geometric.nn.GCNConv")
    path = save_checkpoint(tmp_path / "m.pt", model, {"world_config": CONFIG.to_dict()})
    planner = LearnedPlanner.from_checkpoint(path)
    assert planner.world_config == CONFIG
    s = scenes(seed=4)
    assert torch.equal(planner.logits(s), LearnedPlanner(model, CONFIG).logits(s))


def test_from_checkpoint_needs_a_world(tmp_path: Path) -> None:
    path = save_checkpoint(tmp_path / "m.pt", D2CoPlan(**KW), {})
    with pytest.raises(ValueError, match="world_config"):
        LearnedPlanner.from_checkpoint(path)
    assert LearnedPlanner.from_checkpoint(path, CONFIG)(scenes()).shape == (3, 5)


def test_grid_mismatch_raises() -> None:
    with pytest.raises(ValueError, match="grid=40.*grid=100"):
        LearnedPlanner(D2CoPlan(**KW), WorldConfig())

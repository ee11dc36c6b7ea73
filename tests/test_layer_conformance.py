"""Every graph layer a user can pick (each ``conf/planner/gnn/layer/*.yaml``) passes the same
conformance checks inside D2CoPlan: shapes and gradients, robot-permutation equivariance, an
isolated robot that depends on its own map only, and a checkpoint round trip."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
import torch.nn.functional as F

from d2coplan.configs import config_dir
from d2coplan.data import scenes_to_batch
from d2coplan.hydra_config import compose_config
from d2coplan.nn import load_model, save_checkpoint
from d2coplan.pipeline import build_model
from d2coplan.world import WorldConfig, sample_scenes

SMALL = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=12.0)
LAYER_OPTIONS = sorted(p.stem for p in (config_dir() / "planner" / "gnn" / "layer").glob("*.yaml"))

pytestmark = pytest.mark.usefixtures("one_thread")


def _model(layer: str, encoder: str = "crop"):
    cfg = compose_config([f"planner/gnn/layer={layer}", f"planner/encoder={encoder}",
                          "planner.gnn.features=[12,6]"])  # fmt: skip
    torch.manual_seed(0)
    model = build_model(cfg.planner, SMALL)
    g = torch.Generator().manual_seed(1)
    with torch.no_grad():  # nonzero biases, so that no term hides behind a zero init
        for name, p in model.named_parameters():
            if name.endswith("bias"):
                p.copy_(torch.randn(p.shape, generator=g) * 0.5)
    return model


def _scenes(n_scenes: int, n_robots: int, seed: int):
    return sample_scenes(SMALL, n_scenes, n_robots, torch.Generator().manual_seed(seed))


def test_every_layer_option_is_checked() -> None:
    assert {"graph_filter", "greedy", "offset", "gcn", "sage", "gat", "tag"} <= set(LAYER_OPTIONS)


@pytest.mark.parametrize("layer", LAYER_OPTIONS)
def test_shapes_gradients_and_permutation_equivariance(layer: str) -> None:
    model = _model(layer)
    scenes = _scenes(2, 6, seed=1)
    batch = scenes_to_batch(SMALL, scenes)
    out = model.train()(batch)
    assert out.shape == (12, 5)
    F.cross_entropy(out, torch.zeros(12, dtype=torch.long)).backward()
    for name, p in model.gnn.named_parameters():
        assert p.grad is not None, f"{layer}: {name} gets no gradient"
    assert any(p.grad.abs().sum() > 0 for p in model.encoder.parameters())
    model.eval()
    perm = torch.tensor([3, 0, 5, 1, 4, 2])
    permuted = scenes.clone()
    permuted.robots[0] = scenes.robots[0, perm]
    out_p = model(scenes_to_batch(SMALL, permuted)).view(2, 6, 5)
    ref = model(batch).view(2, 6, 5)
    torch.testing.assert_close(out_p[0], ref[0, perm], rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(out_p[1], ref[1], rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("layer", LAYER_OPTIONS)
def test_an_isolated_robot_depends_on_its_own_map_only(layer: str) -> None:
    model = _model(layer).eval()
    scenes = _scenes(1, 4, seed=5)
    scenes.robots[0] = torch.tensor([[2, 2], [35, 35], [36, 30], [30, 36]])  # robot 0 far away
    batch = scenes_to_batch(SMALL, scenes)
    assert not (batch.edge_index == 0).any()
    out = model(batch)
    other = batch.clone()
    other.local_window = batch.local_window.clone()
    other.local_window[1:] = torch.rand_like(other.local_window[1:]) * (batch.local_window[1:] != 0)
    out_other = model(other)
    torch.testing.assert_close(out_other[0], out[0])
    assert not torch.allclose(out_other[1:], out[1:])
    own = batch.clone()
    own.local_window = batch.local_window.clone()
    own.local_window[0] = own.local_window[0] * 0.5
    assert not torch.allclose(model(own)[0], out[0])


@pytest.mark.parametrize("layer", LAYER_OPTIONS)
def test_checkpoint_round_trip_gives_the_same_logits(layer: str, tmp_path: Path) -> None:
    model = _model(layer).eval()
    batch = scenes_to_batch(SMALL, _scenes(2, 5, seed=2))
    path = save_checkpoint(tmp_path / "m.pt", model, {"world": SMALL.to_dict()})
    again, _ = load_model(path)
    assert type(again.gnn[0]) is type(model.gnn[0])
    torch.testing.assert_close(again(batch), model(batch), rtol=0, atol=0)

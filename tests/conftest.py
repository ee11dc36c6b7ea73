"""Shared fixtures and the tiny-scale overrides the command-line tests run with."""

from __future__ import annotations

import pytest
import torch
from hydra import initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

from d2coplan.configs import config_dir, register_configs

#: a 40 x 40 world (footprint 23) that keeps every command-line test to a few seconds
TINY_WORLD = ["world.grid=40", "world.step=8", "world.sensing_range=3", "world.comm_range=12"]
#: a few seconds of training: 30 scenes of 6 robots, 1 epoch, the crop encoder, small GNN
TINY_TRAIN = [
    "data.n_scenes=30",
    "data.n_robots=6",
    "data.fresh_per_epoch=null",
    "data.rollout_fraction=0",  # rollout states come with fresh scenes only
    "train.epochs=1",
    "train.batch_size=8",
    "train.progress=false",
    "planner/encoder=crop",
    "planner.gnn.features=[16,8]",
    "train.closed_loop_episodes=4",  # the closed-loop line after training: 4 episodes of 3 steps
    "train.closed_loop_steps=3",
]


@pytest.fixture()
def hydra_conf():
    """Hydra initialised on the project's conf/ for ``compose`` (cleared afterwards); the schemas
    are stored first, so a test composes the same way whatever ran before it."""
    register_configs()
    GlobalHydra.instance().clear()
    with initialize_config_dir(str(config_dir()), version_base="1.3"):
        yield
    GlobalHydra.instance().clear()


@pytest.fixture(scope="module")
def one_thread():
    """One torch thread: on a shared 2-core CPU, two OpenMP threads make small steps ~20x slower."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)

"""Write what ``make robot-check`` runs in a torch-free venv: programs, a team's inputs, its actions.

    python -m d2coplan.deploy.teamcheck OUT [--robots 20] [--seed 0] [--checkpoint PATH]

Exports the default recipe's planner (``conf/config.yaml``'s planner on the paper world: untrained
with seeded random biases, or ``--checkpoint``) as ONNX programs into ``OUT/programs`` (with
``robot.py`` beside them) and writes ``OUT/team.npz``: each robot's window, cell, the graph shift
operator and the actions the *batched* planner gives that scene. ``python OUT/programs/robot.py
check OUT/programs OUT/team.npz`` then needs only numpy and onnxruntime.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from ..hydra_config import compose_config
from ..nn.checkpoint import load_model
from ..pipeline import build_model
from ..planners.learned import LearnedPlanner
from ..world import WorldConfig, sample_scenes
from .runtime import robot_inputs
from .writer import export_planner


def default_planner(world: WorldConfig, seed: int = 0) -> torch.nn.Module:
    """The default config's planner on ``world``, untrained, with seeded random biases (no ties)."""
    cfg = compose_config([])
    torch.manual_seed(seed)
    model = build_model(cfg.planner, world).eval()
    g = torch.Generator().manual_seed(seed + 1)
    with torch.no_grad():
        for name, p in model.named_parameters():
            if name.endswith("bias"):
                p.copy_(torch.randn(p.shape, generator=g) * 0.3)
    return model


def write_team(out: Path, robots: int = 20, seed: int = 0, checkpoint: str | None = None) -> Path:
    """Programs and ``team.npz`` under ``out``; returns the npz's path."""
    world = WorldConfig()
    if checkpoint:
        model, _ = load_model(checkpoint)
    else:
        model = default_planner(world, seed)
    export_planner(model, out / "programs", formats=["onnx"])
    scene = sample_scenes(world, 1, robots, torch.Generator().manual_seed(seed))
    actions = LearnedPlanner(model, world)(scene)[0].numpy()
    windows, pos, shift = robot_inputs(world, scene)
    path = out / "team.npz"
    np.savez(path, windows=windows, pos=pos, shift=shift, actions=actions)
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--robots", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--checkpoint", default=None)
    args = ap.parse_args()
    path = write_team(args.out, args.robots, args.seed, args.checkpoint)
    print(f"wrote {args.out / 'programs'} and {path}")


if __name__ == "__main__":
    main()

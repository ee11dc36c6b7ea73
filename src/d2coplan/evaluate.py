"""Evaluate planners: ``python -m d2coplan.evaluate [experiment=<preset>] [overrides]``.

Runs the registered experiment named by ``evaluate.kind`` (:data:`d2coplan.experiments.EXPERIMENTS`:
scaling = the paper's Fig. 4/5, rollout, generalization = Tables I/II, dmp = Fig. 6/7, report).
Everything is written under Hydra's run dir, plus ``evaluate.json`` with what the experiment
returned.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from . import experiments
from .configs import config_dir, register_configs
from .files import atomic_write_json
from .hydra_config import exit_on_bad_overrides, load
from .nn import deterministic_kernels, flush_denormals, keep_freed_memory

register_configs()

RESULT_FILE = "evaluate.json"


def run(cfg: DictConfig, output_dir: str | Path) -> dict[str, Any]:
    """Run the experiment ``cfg.evaluate.kind`` and write ``evaluate.json`` into ``output_dir``."""

    config = load(cfg)  # every value checked (typed) before any work; the library gets the types
    result = experiments.run(str(config.evaluate.kind), config, output_dir)
    atomic_write_json(result, Path(output_dir) / RESULT_FILE)
    return result


@hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="config")
def main(cfg: DictConfig) -> None:
    """Hydra entry point."""

    deterministic_kernels()  # same seed and threads -> same bits under any load (d2coplan.nn.perf)
    keep_freed_memory()  # reuse freed activation pages (see d2coplan.nn.perf)
    flush_denormals()  # subnormal weights of trained models are slow on the CPU (d2coplan.nn.perf)
    output_dir = Path(HydraConfig.get().runtime.output_dir)
    run(cfg, output_dir)
    print(f"results: {output_dir}", flush=True)


if __name__ == "__main__":
    exit_on_bad_overrides(sys.argv[1:])  # e.g. planner/gnn/edges=null: a hint, not a traceback
    main()

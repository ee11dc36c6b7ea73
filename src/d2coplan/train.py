"""Train D2CoPlan by imitation of the Expert: ``python -m d2coplan.train [overrides]``.

Composes the config, hands the typed objects to :mod:`d2coplan.pipeline` and returns the best
validation loss (what ``--multirun hydra/sweeper=optuna_val`` minimises). Everything is written
under Hydra's run dir: ``metrics.json``, ``planner.pt``, ``best.pt``/``last.pt`` and ``logs/``.
With ``mapper`` other than ``oracle`` the run trains the map predictor under ``regime``.
After an oracle run on static targets it prints (and ``metrics.json`` holds, as ``closed_loop``)
a closed-loop line beside the one-step table: ``train.closed_loop_episodes`` seeded episodes of
``train.closed_loop_steps`` steps, D2CoPlan vs DG in % of the per-step Expert, with the paired
interval (:func:`d2coplan.experiments.closed_loop.train_line`; ``0`` episodes: off).
``torchrun --nproc_per_node=K -m d2coplan.train ...`` trains with K data-parallel ranks
(:mod:`d2coplan.distributed`); rank 0 alone prints and writes.
"""

from __future__ import annotations

import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from . import distributed
from .config.run_files import check_resume_config, restore_run_files
from .configs import config_dir, register_configs
from .evaluation import format_table
from .experiments.closed_loop import train_line
from .experiments.dmp import chain_coverage
from .hydra_config import (
    check_checkpoint,
    check_planner,
    exit_on_bad_overrides,
    keep_first_config,
    load,
    restore_first_config,
)
from .mappers import MAPPERS
from .nn import deterministic_kernels, flush_denormals, keep_freed_memory
from .paths import LAST_FILE
from .pipeline import METRICS_FILE, run_regime, train_planner, world_of, write_metrics
from .run_config import TRAIN_RESUME_MAY_CHANGE
from .runlock import RunDirLocked, run_lock

register_configs()


@hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="config")
def main(cfg: DictConfig) -> float:
    """Hydra entry point; returns the best validation loss (what an Optuna sweep minimises)."""

    deterministic_kernels()  # same seed and threads -> same bits under any load (d2coplan.nn.perf)
    keep_freed_memory()  # reuse freed activation pages: ~1.6x faster CPU steps (benchmarks/train_step.py)
    flush_denormals()  # subnormal weights late in training: ~2.6x slower steps (benchmarks/denormals.py)
    run = load(cfg)
    check_planner(run, learned=True)
    check_checkpoint(run)
    out = Path(HydraConfig.get().runtime.output_dir)
    distributed.from_submitit()  # a submitit task learns its rank here (torchrun's is in the env)
    main_rank = distributed.env_rank() == 0
    try:
        with run_lock(out, enabled=main_rank):  # one run directory, one writer (rank 0 holds it)
            return _main(cfg, run, out, main_rank)
    except RunDirLocked:
        restore_run_files(out)  # our Hydra start rewrote the live run's .hydra/ files
        raise


def _main(cfg: DictConfig, run, out: Path, main_rank: bool) -> float:
    """:func:`main` holding the run directory's lock."""
    # before any data is made: a resume may change only how long / where it runs and logs
    check_resume_config(
        out, cfg, run.train.resume, TRAIN_RESUME_MAY_CHANGE, last=LAST_FILE, write=main_rank
    )
    first = keep_first_config(out, resume=run.train.resume) if main_rank else None
    try:
        if not MAPPERS.lookup(str(run.mapper.name)).needs_regime:  # the Oracle: static training
            world = world_of(run.world)
            metrics = train_planner(
                world, run.planner, run.data, run.train, out, run.seed, run.device
            )
        else:
            metrics = run_regime(run, out, score_chain=chain_coverage)
    except ValueError as err:
        if run.train.resume and "cannot resume" in str(err) and first is not None:
            restore_first_config(out, first)  # the refused run leaves the original config
        raise
    if distributed.env_rank() == 0:
        static = not MAPPERS.lookup(str(run.mapper.name)).needs_regime
        if static and run.train.closed_loop_episodes:
            world = world_of(run.world)
            if world.moving:
                print("closed loop: skipped (moving targets; see experiment=closed_loop)")
            else:  # after training and scoring: leaves the global RNG as it was
                metrics["closed_loop"] = train_line(
                    metrics["checkpoint"],
                    world,
                    int(run.data.n_robots),
                    int(run.train.closed_loop_episodes),
                    int(run.train.closed_loop_steps),
                )
                write_metrics(metrics, out)
        print(format_table(metrics), flush=True)
        print(f"metrics: {out / METRICS_FILE}", flush=True)
    if metrics.get("best_val_loss") is None:
        raise KeyError(
            f"the run returned no 'best_val_loss' to optimise; it returned {sorted(metrics)}"
        )
    return float(metrics["best_val_loss"])


if __name__ == "__main__":
    exit_on_bad_overrides(sys.argv[1:])  # e.g. planner/gnn/edges=null: a hint, not a traceback
    distributed.patch_argv()  # under torchrun, ranks other than 0 write no .hydra/ folder
    main()

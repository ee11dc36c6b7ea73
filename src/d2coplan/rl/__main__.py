"""Fine-tune D2CoPlan with multi-agent PPO: ``python -m d2coplan.rl [overrides]``.

Composes ``conf/rl.yaml`` (its own primary config, reusing the ``world`` group), builds the typed
:class:`~d2coplan.rl.config.RLConfig` and runs :func:`~d2coplan.rl.ppo.train_rl` into Hydra's run
dir (``last.pt``, ``rl_planner.pt``, ``metrics.json``, ``learning_curve.png``, ``logs/``).
"""

from __future__ import annotations

from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from ..config.run_files import check_resume_config, restore_run_files
from ..configs import config_dir, register_configs
from ..evaluation import format_interval
from ..hydra_config import check_known_keys
from ..nn import deterministic_kernels, flush_denormals
from ..paths import resolve_checkpoint, resolve_path
from ..run_config import RL_RESUME_MAY_CHANGE
from ..runlock import RunDirLocked, run_lock
from .config import RLConfig
from .ppo import LAST, METRICS, train_rl

register_configs()


@hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="rl")
def main(cfg: DictConfig) -> float:
    """Hydra entry point; returns the RL planner's mean greedy evaluation coverage."""

    deterministic_kernels()  # same seed and threads -> same bits under any load (d2coplan.nn.perf)
    flush_denormals()  # subnormal weights of trained models are slow on the CPU (d2coplan.nn.perf)
    check_known_keys(cfg)  # +rl.key=... of a key the schema lacks fails instead of being dropped
    run = OmegaConf.to_object(cfg)
    if not isinstance(run, RLConfig):
        raise TypeError(f"expected the rl config (conf/rl.yaml), got {type(run).__name__}")
    if run.checkpoint:
        run.checkpoint = str(resolve_checkpoint(run.checkpoint))
    if run.dmp_checkpoint:
        run.dmp_checkpoint = str(resolve_path(run.dmp_checkpoint))
    out = Path(HydraConfig.get().runtime.output_dir)
    try:
        with run_lock(out):  # one run directory, one writer
            # a refused resume leaves the run's .hydra/ files as they were
            check_resume_config(out, cfg, run.resume, RL_RESUME_MAY_CHANGE, last=LAST)
            metrics = train_rl(run, out)
    except RunDirLocked:
        restore_run_files(out)  # our Hydra start rewrote the live run's .hydra/ files
        raise
    ev = metrics.get("evaluation") or {}
    for name, v in ev.get("mean", {}).items():
        print(f"{name}: {v:.1f} ({ev.get('ratio', {}).get(name, float('nan')):.1f} % of expert)")
    if "ceiling" in ev:  # covered_once on static targets: no planner covers more
        c = ev["ceiling"]
        print(f"every target covered: {c['targets']:.1f} ({c['ratio']:.1f} % of expert)")
    for name, d in ev.get("diff", {}).items():
        print(f"rl - {name}: {format_interval(d, 2)} expert points")
    print(f"metrics: {out / METRICS}", flush=True)
    return float(ev.get("mean", {}).get("rl", float("nan")))


if __name__ == "__main__":
    main()

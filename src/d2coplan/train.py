"""Train D2CoPlan by imitation of the Expert: ``python -m d2coplan.train [overrides]``.

Builds the world, the (cached) Expert-labelled dataset and the D2CoPlan described by
``conf/planner/gnn.yaml``, trains it with :func:`d2coplan.training.fit`, then scores the test split
(``test_accuracy`` and coverage relative to the Expert for D2CoPlan, DG and Random). Everything is
written under Hydra's run dir: ``metrics.json``, ``planner.pt`` (the best-validation model, for
``planner.checkpoint=``), ``best.pt``/``last.pt`` and ``logs/``. Returns the best validation loss,
so ``--multirun hydra/sweeper=optuna_val`` can minimise it.

With ``mapper`` other than ``oracle`` the run is handed to :func:`d2coplan.regimes.run_regime`.
"""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path
from typing import Any

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from .configs import (
    check_planner_name,
    config_dir,
    d2coplan_kwargs,
    register_configs,
    resolve_path,
    train_options,
    world_config,
)
from .io import atomic_write_json

log = logging.getLogger(__name__)
register_configs()

PLANNER_FILE = "planner.pt"
METRICS_FILE = "metrics.json"


def resolve_device(name: str) -> torch.device:
    """``auto`` -> cuda when available, else cpu; anything else as ``torch.device``."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dev = torch.device(name)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise RuntimeError(f"device={name!r} but CUDA is not available; use device=cpu")
    return dev


def build_model(cfg: DictConfig):
    """The D2CoPlan of ``cfg.planner`` for the world of ``cfg.world``."""
    from .nn import D2CoPlan

    return D2CoPlan(**d2coplan_kwargs(cfg.planner, world_config(cfg.world)))


def load_dataset(cfg: DictConfig, world, progress: bool = True):
    """``(dataset, path, cache_hit)`` of ``cfg.data`` (cached under ``data.cache_dir``)."""
    from .data import load_or_generate

    d = cfg.data
    return load_or_generate(
        world,
        n_scenes=int(d.n_scenes),
        n_robots=int(d.n_robots),
        seed=int(d.seed),
        cache_dir=resolve_path(d.cache_dir),
        chunk=int(d.chunk),
        progress=progress,
    )


@torch.no_grad()
def score_test(
    model, world, dataset, index: torch.Tensor, batch_size: int, device, seed: int = 0
) -> dict[str, float]:
    """Accuracy vs Expert labels and coverage ratios vs Expert on scenes ``index`` of ``dataset``.

    A ratio is the mean over scenes of (planner coverage / Expert coverage); D2CoPlan acts by the
    argmax of its logits, exactly as :class:`~d2coplan.planners.learned.LearnedPlanner` does.
    """
    from .data import scenes_to_batch
    from .planners import DecentralizedGreedy, RandomPlanner
    from .world import coverage

    model.eval()
    dg, rnd = DecentralizedGreedy(world), RandomPlanner(world, seed=seed)
    sums = {"d2coplan": 0.0, "dg": 0.0, "random": 0.0}
    cov_sum = {"expert": 0.0, "d2coplan": 0.0, "dg": 0.0, "random": 0.0}
    correct = total = 0
    loss_sum = 0.0
    for i in range(0, len(index), batch_size):
        idx = index[i : i + batch_size]
        scenes, labels = dataset.scenes(idx), dataset.actions(idx)
        batch = scenes_to_batch(world, scenes, labels).to(device)
        logits = model(batch)
        loss_sum += float(torch.nn.functional.cross_entropy(logits, batch.y, reduction="sum"))
        pred = logits.argmax(-1).cpu().view_as(labels)
        correct += int((pred == labels).sum())
        total += labels.numel()
        expert = coverage(world, scenes, labels).double().clamp_min(1)
        cov_sum["expert"] += float(expert.sum())
        for name, acts in (("d2coplan", pred), ("dg", dg(scenes)), ("random", rnd(scenes))):
            c = coverage(world, scenes, acts).double()
            sums[name] += float((c / expert).sum())
            cov_sum[name] += float(c.sum())
    n = max(1, len(index))
    return {
        "test_loss": loss_sum / max(1, total),
        "test_accuracy": correct / max(1, total),
        "coverage_ratio_vs_expert": sums["d2coplan"] / n,
        "dg_coverage_ratio_vs_expert": sums["dg"] / n,
        "random_coverage_ratio_vs_expert": sums["random"] / n,
        "expert_coverage_mean": cov_sum["expert"] / n,
        "coverage_mean": cov_sum["d2coplan"] / n,
        "dg_coverage_mean": cov_sum["dg"] / n,
        "random_coverage_mean": cov_sum["random"] / n,
    }


def train_planner(cfg: DictConfig, output_dir: str | Path) -> dict[str, Any]:
    """Train and score D2CoPlan on ground-truth maps; writes into ``output_dir``, returns metrics."""
    from .training import cross_entropy_loss, fit

    t0 = time.perf_counter()
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    check_planner_name(cfg.planner.name)
    if cfg.planner.name != "gnn":
        raise ValueError(
            f"planner={cfg.planner.name} is not learned: python -m d2coplan.train needs planner=gnn "
            "(python -m d2coplan.evaluate compares expert, dg and random)"
        )
    if cfg.train.threads:
        torch.set_num_threads(int(cfg.train.threads))
    device = resolve_device(cfg.device)
    world = world_config(cfg.world)
    opts = train_options(cfg.train, seed=cfg.seed)

    dataset, data_path, cache_hit = load_dataset(cfg, world, progress=bool(cfg.train.progress))
    t_data = time.perf_counter() - t0
    train_idx, val_idx, test_idx = (dataset.split(s) for s in ("train", "val", "test"))
    if len(train_idx) == 0 or len(val_idx) == 0 or len(test_idx) == 0:
        raise ValueError(
            f"data.n_scenes={cfg.data.n_scenes} leaves an empty train/val/test split (60/20/20); "
            "allowed: n_scenes >= 5"
        )

    torch.manual_seed(int(cfg.seed))
    model = build_model(cfg).to(device)
    bs = int(cfg.train.batch_size)
    result = fit(
        model,
        cross_entropy_loss(model),
        lambda g: dataset.batches(train_idx, bs, shuffle=True, generator=g),
        lambda: dataset.batches(val_idx, bs),
        opts,
        output_dir,
        device=device,
    )
    t_train = time.perf_counter() - t0 - t_data

    from .nn.checkpoint import save_checkpoint

    ckpt = output_dir / PLANNER_FILE
    save_checkpoint(
        ckpt,
        model,
        {
            "world_config": world.to_dict(),
            "val_loss": result.best_val_loss,
            "epoch": result.best_epoch,
            "planner": OmegaConf.to_container(cfg.planner, resolve=True),
        },
    )

    n_eval = len(test_idx) if cfg.train.eval_trials is None else int(cfg.train.eval_trials)
    scored = test_idx[: max(1, min(n_eval, len(test_idx)))]
    metrics: dict[str, Any] = {"val_loss": result.best_val_loss, "best_epoch": result.best_epoch}
    metrics.update(
        score_test(model, world, dataset, scored, int(cfg.train.eval_batch_size), device, cfg.seed)
    )
    last = result.history[-1] if result.history else {}
    metrics.update(
        {
            "final_train_loss": last.get("train_loss", math.nan),
            "final_train_accuracy": last.get("train_accuracy", math.nan),
            "final_val_accuracy": last.get("val_accuracy", math.nan),
            "wall_time_s": time.perf_counter() - t0,
            "data_time_s": t_data,
            "train_time_s": t_train,
            "scale": {
                "n_scenes": len(dataset),
                "n_train": len(train_idx),
                "n_val": len(val_idx),
                "n_test": len(test_idx),
                "n_test_scored": len(scored),
                "n_robots": dataset.n_robots,
                "epochs": opts.epochs,
                "epochs_this_run": len(result.history) - result.resumed_from,
                "batch_size": bs,
                "encoder": str(cfg.planner.encoder.kind),
                "n_parameters": sum(p.numel() for p in model.parameters()),
                "device": str(device),
                "threads": torch.get_num_threads(),
            },
            "checkpoint": str(ckpt),
            "dataset": None if data_path is None else str(data_path),
            "dataset_cache_hit": bool(cache_hit),
        }
    )
    write_metrics(metrics, output_dir)
    return metrics


def run(cfg: DictConfig, output_dir: str | Path) -> dict[str, Any]:
    """One training run: the oracle-map planner, or a map-predictor regime when ``mapper != oracle``."""
    check_planner_name(cfg.planner.name)
    if cfg.mapper.name == "oracle":
        return train_planner(cfg, output_dir)
    try:
        from .regimes import run_regime
    except ImportError as err:
        raise RuntimeError(
            f"mapper={cfg.mapper.name} needs d2coplan.regimes.run_regime, which could not be "
            f"imported ({err}); use mapper=oracle"
        ) from err
    metrics = dict(run_regime(cfg, Path(output_dir)))
    if not (Path(output_dir) / METRICS_FILE).is_file():
        write_metrics(metrics, output_dir)
    return metrics


def write_metrics(metrics: dict[str, Any], output_dir: str | Path) -> Path:
    """``metrics.json`` in ``output_dir`` (atomic)."""
    path = Path(output_dir) / METRICS_FILE
    atomic_write_json(metrics, path)
    return path


def format_table(metrics: dict[str, Any]) -> str:
    """Markdown table of the headline numbers of a run."""
    rows = [
        ("val_loss", "best validation loss"),
        ("test_accuracy", "test accuracy vs Expert actions"),
        ("coverage_ratio_vs_expert", "D2CoPlan coverage / Expert"),
        ("dg_coverage_ratio_vs_expert", "DG coverage / Expert"),
        ("random_coverage_ratio_vs_expert", "Random coverage / Expert"),
        ("expert_coverage_mean", "Expert targets covered (mean)"),
        # map-predictor regimes (mapper=dmp)
        ("coverage_oracle_expert", "Oracle + Expert targets covered (mean)"),
        ("coverage_dmp_d2coplan", "DMP + D2CoPlan targets covered (mean)"),
        ("coverage_dmp_dg", "DMP + DG targets covered (mean)"),
        ("ratio_dmp_d2coplan", "DMP + D2CoPlan / Oracle + Expert"),
        ("ratio_dmp_dg", "DMP + DG / Oracle + Expert"),
        ("map_weighted_ce", "map weighted cross-entropy (test)"),
        ("map_iou", "map IoU (test)"),
        ("wall_time_s", "wall time (s)"),
    ]
    lines = ["| metric | value |", "|---|---|"]
    for key, label in rows:
        if key in metrics and isinstance(metrics[key], int | float):
            lines.append(f"| {label} | {metrics[key]:.4f} |")
    scale = metrics.get("scale")
    if isinstance(scale, dict):
        desc = ", ".join(f"{k}={v}" for k, v in scale.items())
        lines.append(f"| scale | {desc} |")
    return "\n".join(lines)


@hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="config")
def main(cfg: DictConfig) -> float:
    """Hydra entry point; returns the best validation loss (what an Optuna sweep minimises)."""
    from .nn import keep_freed_memory

    keep_freed_memory()  # reuse freed activation pages: ~1.6x faster CPU steps (benchmarks/train_step.py)
    output_dir = Path(HydraConfig.get().runtime.output_dir)
    metrics = run(cfg, output_dir)
    print(format_table(metrics), flush=True)
    print(f"metrics: {output_dir / METRICS_FILE}", flush=True)
    if metrics.get("val_loss") is None:
        raise KeyError(f"the run returned no 'val_loss' to optimise; it returned {sorted(metrics)}")
    return float(metrics["val_loss"])


if __name__ == "__main__":
    main()

"""The library behind ``python -m d2coplan.train``: typed configs in, a trained and scored planner out.

Nothing here reads Hydra configs: the loader (:mod:`d2coplan.hydra_config`) turns the composed
config into the typed :class:`~d2coplan.configs.Config`, and these functions take its parts.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
import warnings
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import torch

from .. import distributed
from ..data import load_or_generate
from ..evaluation import score_test
from ..files import atomic_write_json, atomic_write_text
from ..memory import check_widths
from ..nn import D2CoPlan, PairOverlaps, save_checkpoint
from ..nn.layer_args import layer_kwargs, takes_edge_attr
from ..nn.model import accepts
from ..nn.specs import from_spec, plain_data, resolve_target
from ..paths import METRICS_FILE, PLANNER_FILE, RUN_NOTES_FILE, resolve_path, run_notes
from ..training import TrainConfig, fit, planner_loss
from ..world import WorldConfig
from .fresh import fresh_batches, fresh_total


def resolve_device(name: str) -> torch.device:
    """``auto`` -> cuda when available, else cpu; anything else as ``torch.device``."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dev = torch.device(name)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise RuntimeError(f"device={name!r} but CUDA is not available; use device=cpu")
    return dev


def world_of(node: Any) -> WorldConfig:
    """:class:`WorldConfig` from a world schema object or a plain mapping."""
    if isinstance(node, WorldConfig):
        return node
    d = dataclasses.asdict(node) if dataclasses.is_dataclass(node) else dict(node)
    return WorldConfig.from_dict(d)


def _spec(node: Any) -> dict[str, Any]:
    """A component node (schema object or mapping) as a plain ``_target_`` spec."""

    if dataclasses.is_dataclass(node):
        return dataclasses.asdict(node)
    return plain_data(node)


def _edge_width(spec: dict[str, Any] | None, world: WorldConfig, trusted: list[str]) -> int:
    """Features per edge of the ``planner.gnn.edges`` spec (``None``: D2CoPlan's default, offset
    and distance), from a throwaway module built without touching the global RNG."""
    if spec is None:
        edges = functools.partial(PairOverlaps, overlaps=False)
    else:
        edges = from_spec(spec, "edges", trusted)
    geo = {"step": int(world.step), "sensing_range": int(world.sensing_range)}
    with torch.random.fork_rng(devices=[]):
        return int(edges(**geo, comm_range=float(world.comm_range)).out_features)


def build_model(planner: Any, world: WorldConfig) -> D2CoPlan:
    """The D2CoPlan of a ``planner`` config (its encoder, graph layer, edge and head nodes) for ``world``.

    The config is the user's own, so the modules its targets name are trusted for this build
    (each target is still checked against its kind's base class before it is called). The layer
    option's keys are fitted to the class its ``_target_`` names
    (:func:`~d2coplan.nn.layer_args.layer_kwargs`: only what its constructor takes, ``edge_dim``
    from the edge features), so ``planner.gnn.layer._target_=torch_geometric.nn.<Conv>`` works
    from any layer option; ``planner/gnn/edges=none`` (``_target_: null``) gives no edge features.
    """
    gnn = planner.gnn
    check_widths(gnn.features, "planner.gnn.features")  # before allocating the layers
    layer = _spec(gnn.layer)
    parts = {"encoder": _spec(planner.encoder), "head": _spec(planner.head)}
    edges = getattr(gnn, "edges", None)
    edge_spec = None if edges is None else _spec(edges)
    no_edges = edge_spec is not None and edge_spec.get("_target_") is None
    if edge_spec is not None and not no_edges:
        parts["edges"] = edge_spec
    parts["layer"] = layer
    trusted = sorted({str(p["_target_"]).rpartition(".")[0] for p in parts.values()})
    cls = resolve_target(str(layer.get("_target_")), "layer", trusted)
    width = None
    if takes_edge_attr(cls) and not no_edges:
        width = _edge_width(parts.get("edges"), world, trusted)
    parts["layer"] = {"_target_": layer["_target_"], **layer_kwargs(cls, layer, width)}
    if int(gnn.k_hops) != 1 and not accepts(cls, "K"):
        warnings.warn(
            f"planner.gnn.k_hops={gnn.k_hops} has no effect: {cls.__name__} takes no K (one hop "
            "per layer); more hops need a layer with K (planner/gnn/layer=graph_filter | tag) "
            "or more layers (planner.gnn.features)",
            stacklevel=2,
        )
    return D2CoPlan(
        grid=int(world.grid),
        step=int(world.step),
        sensing_range=int(world.sensing_range),
        comm_range=float(world.comm_range),
        gnn_features=[int(f) for f in gnn.features],
        k_hops=int(gnn.k_hops),
        dropout=float(planner.dropout),
        trusted_modules=trusted,
        **({"edges": False} if no_edges else {}),
        **parts,
    )


def load_dataset(data: Any, world: WorldConfig, progress: bool = True):
    """``(dataset, path, cache_hit)`` of a ``data`` config (cached under ``data.cache_dir``)."""
    return load_or_generate(
        world,
        n_scenes=int(data.n_scenes),
        n_robots=int(data.n_robots),
        seed=int(data.seed),
        cache_dir=resolve_path(data.cache_dir),
        chunk=int(data.chunk),
        progress=progress,
    )


def train_planner(
    world: WorldConfig,
    planner: Any,
    data: Any,
    train: TrainConfig,
    output_dir: str | Path,
    seed: int = 0,
    device: str = "cpu",
) -> dict[str, Any]:
    """Train and score D2CoPlan on ground-truth maps; writes into ``output_dir``, returns metrics.

    Under ``torchrun --nproc_per_node=K`` the K ranks train one model with DDP: rank ``r`` learns
    from its shard ``r`` of the training scenes (:func:`d2coplan.distributed.shard`), each rank
    validates its part of the validation split (:func:`d2coplan.distributed.spread`; the sums are
    added over the ranks, so the validation loss is the whole split's), rank 0 scores the whole
    test split, and rank 0 alone writes checkpoints and ``metrics.json`` (every rank returns rank
    0's metrics). Effective batch: ``batch_size x K`` scenes per step.
    """
    dev = resolve_device(device)
    with distributed.process_group(dev) as (dist, dev):
        return _train_planner(world, planner, data, train, output_dir, seed, dev, dist)


def _train_planner(
    world: WorldConfig,
    planner: Any,
    data: Any,
    train: TrainConfig,
    output_dir: str | Path,
    seed: int,
    dev: torch.device,
    dist: distributed.Dist,
) -> dict[str, Any]:
    """:func:`train_planner` on the ranks ``dist`` (one rank: exactly the single-process run)."""
    t0, c0 = time.perf_counter(), time.process_time()
    output_dir = distributed.shared_dir(output_dir, dist)
    if dist.is_main:
        output_dir.mkdir(parents=True, exist_ok=True)
    if train.threads:
        torch.set_num_threads(int(train.threads))
    if dist.is_main:  # generates (and caches) the dataset once; the others then read the cache
        dataset, data_path, cache_hit = load_dataset(data, world, progress=bool(train.progress))
    distributed.barrier(dist)
    if not dist.is_main:
        dataset, data_path, cache_hit = load_dataset(data, world, progress=False)
    t_data = time.perf_counter() - t0
    train_idx, val_idx, test_idx = (dataset.split(s) for s in ("train", "val", "test"))
    if len(train_idx) == 0 or len(val_idx) == 0 or len(test_idx) == 0:
        raise ValueError(
            f"data.n_scenes={data.n_scenes} leaves an empty train/val/test split (60/20/20); "
            "allowed: n_scenes >= 5"
        )
    if train.train_scenes is not None:
        train_idx = train_idx[: train.train_scenes]
    if train.val_scenes is not None:
        val_idx = val_idx[: train.val_scenes]
    rank_idx = distributed.shard(train_idx, dist)  # all of train_idx with one rank
    regret = train.loss == "regret"
    if regret:  # the Expert's per-action gains, for the loss and its validation value
        dataset = dataset.with_gains()
    torch.manual_seed(int(seed))
    model = build_model(planner, world).to(dev)
    net = distributed.wrap(model, dist, dev)  # DDP averages the gradients over the ranks
    bs = int(train.batch_size)
    if dist.active and dist.is_main:
        print(distributed.describe(dist, bs), flush=True)
    data_key = {k: v for k, v in _spec(data).items() if k != "cache_dir"}
    if getattr(data, "fresh_per_epoch", None):  # new labelled scenes each epoch (per rank)
        train_source = fresh_batches(
            world, data, bs, regret, dist.rank, dist.world_size, model=model, device=dev
        )
    else:
        train_source = lambda g: dataset.batches(rank_idx, bs, shuffle=True, generator=g)  # noqa: E731
    result = fit(
        model,
        planner_loss(net, train),
        train_source,
        scored_every_epoch(
            model, lambda: dataset.batches(distributed.spread(val_idx, dist), bs), dev
        ),
        train,
        output_dir,
        device=dev,
        seed=int(seed),
        context={"world": world.to_dict(), "data": data_key, "planner": model.spec},
        dist=dist,
        val_loss_fn=planner_loss(model, train, lossless=True),  # no DDP collective, no drops
    )
    t_train = time.perf_counter() - t0 - t_data
    if not dist.is_main:  # rank 0 scores and writes; every rank returns its metrics
        return distributed.broadcast(None, dist)

    ckpt = output_dir / PLANNER_FILE
    extra = {"world": world.to_dict(), "val_loss": result.best_val_loss, "epoch": result.best_epoch}
    save_checkpoint(ckpt, model, extra)

    n_eval = len(test_idx) if train.eval_trials is None else int(train.eval_trials)
    scored = test_idx[: max(1, min(n_eval, len(test_idx)))]
    metrics: dict[str, Any] = {
        "best_val_loss": result.best_val_loss,  # train.loss on the validation split, best epoch
        "best_epoch": result.best_epoch,
        "loss": train.loss,
        "ce_weight": float(train.ce_weight) if regret else None,
        "comm_drop": float(train.comm_drop),  # messages lost in training only; scoring keeps all
    }
    metrics.update(score_test(model, world, dataset, scored, int(train.eval_batch_size), dev, seed))
    last = result.history[-1] if result.history else {}
    metrics.update(
        {
            "final_train_loss": last.get("train_loss", math.nan),
            "final_train_accuracy": last.get("train_accuracy", math.nan),
            "final_val_accuracy": last.get("val_accuracy", math.nan),
            "wall_time_s": time.perf_counter() - t0,
            "data_time_s": t_data,
            "train_time_s": t_train,
            "cpu_time_s": time.process_time() - c0,  # this process, all its threads (data included)
            "scale": {
                "n_scenes": len(dataset),
                **_train_data(data, len(rank_idx), dist.world_size, int(train.epochs)),
                "n_val": len(val_idx),
                "n_test": len(test_idx),
                "n_test_scored": len(scored),
                "n_robots": dataset.n_robots,
                "epochs": train.epochs,
                "epochs_this_run": len(result.history) - result.resumed_from,
                "batch_size": bs,
                "effective_batch_size": bs * dist.world_size,
                "world_size": dist.world_size,
                "backend": dist.backend,
                "encoder": _encoder_name(model),
                "n_parameters": sum(p.numel() for p in model.parameters()),
                "device": str(dev),
                "threads": torch.get_num_threads(),
            },
            "checkpoint": str(ckpt),
            "dataset": None if data_path is None else str(data_path),
            "dataset_cache_hit": bool(cache_hit),
        }
    )
    write_metrics(metrics, output_dir)
    return distributed.broadcast(metrics, dist)


def scored_every_epoch(
    model: D2CoPlan, make: Callable[[], Iterable], device: torch.device | str = "cpu"
) -> Callable[[], Iterable]:
    """Validation batches (each rank its part): built once and kept on ``device`` (the model's),
    with the model's stateless inputs computed once (:meth:`~d2coplan.nn.D2CoPlan.fixed_inputs`),
    when it has them (the default's counts and overlaps: 1 s of every epoch, the same bits); else
    ``make`` itself."""
    if not model.inputs_fixed():
        return make
    kept: list[Any] = []
    dev = torch.device(device)

    def batches() -> list[Any]:
        if not kept:
            kept.extend(model.fixed_inputs(b if dev.type == "cpu" else b.to(dev)) for b in make())
        return kept

    return batches


def _train_data(data: Any, per_rank: int, world_size: int, epochs: int) -> dict[str, Any]:
    """``metrics.json``'s ``scale`` keys that say which scenes training used: fresh ones
    (``data.fresh_per_epoch``) or the cached train split (``per_rank`` scenes on each rank)."""
    fresh = fresh_total(data, world_size)
    per_epoch = fresh if fresh else per_rank * world_size
    return {
        "train_data": "fresh" if fresh else "cached",
        "train_scenes_per_epoch": per_epoch,
        "train_scenes_per_rank": per_epoch // world_size,
        "train_scenes_total": per_epoch * epochs if fresh else per_epoch,
        "fresh_scenes_per_epoch": fresh,
    }


def _encoder_name(model: D2CoPlan) -> str:
    """``crop`` / ``full`` for the shipped encoders, else the class name."""
    name = type(model.encoder).__name__
    return {"CropMapEncoder": "crop", "FullMapEncoder": "full", "CountEncoder": "counts"}.get(
        name, name
    )


def write_metrics(metrics: dict[str, Any], output_dir: str | Path) -> Path:
    """``metrics.json`` in ``output_dir`` (atomic), and ``CHECKPOINTS.md`` beside it."""
    path = Path(output_dir) / METRICS_FILE
    atomic_write_json(metrics, path)
    atomic_write_text(run_notes(output_dir), Path(output_dir) / RUN_NOTES_FILE)
    return path

"""Training regimes for the map predictor and the planner (SPEC "The map predictor (DMP)").

Each regime is a small function that says which parameters learn from which loss:

* :func:`separate` -- the planner learns from the action loss on ground-truth next-step maps; the
  DMP learns from the weighted map loss; the two are composed afterwards.
* :func:`joint` -- DMP and planner learn together, from scratch, from the action loss through the
  chain DMP -> planner.
* :func:`frozen` -- the planner is pre-trained on ground-truth maps (or loaded from
  ``planner.checkpoint``) and frozen (``requires_grad_(False)``, eval mode); only the DMP learns,
  from the unweighted action cross-entropy against Expert labels, through the frozen planner.

:func:`run_regime` (called by ``python -m d2coplan.train mapper=dmp regime=<name>``) builds the
moving-target dataset, runs the regime, scores Oracle + Expert, DMP + DG and DMP + D2CoPlan on the
test split and writes ``metrics.json``. Every stage trains with :func:`d2coplan.training.fit`.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from .data.moving import MovingDataset, load_or_generate_moving, moving_config
from .io import atomic_save, atomic_write_json, atomic_write_text
from .nn.dmp import DMP, DMPPlanner, map_iou, weighted_map_loss
from .world import WorldConfig, coverage

log = logging.getLogger(__name__)

REGIMES = ("separate", "joint", "frozen")
METRICS_FILE = "metrics.json"
PER_SCENE_FILE = "coverage_per_scene.json"
DMP_FILE = "dmp.pt"
PLANNER_FILE = "planner.pt"


# ---------------------------------------------------------------------------------------------
# options (the regime and mapper YAMLs hold exactly these keys; unknown keys raise)


@dataclass
class StageOptions:
    """One training stage (``fit`` call)."""

    epochs: int = 10  # passes over the stage's training episodes; best-validation weights kept
    batch_size: int = 16  # episodes per batch (all their robots form one graph batch)
    lr: float = 5e-3  # Adam learning rate at the start of the cosine schedule
    weight_decay: float = 1e-5  # Adam weight decay
    lr_min: float = 1e-6  # learning rate at the last epoch
    train_scenes: int | None = None  # use only the first k training episodes (None: all)
    val_scenes: int | None = None  # use only the first k validation episodes (None: all)


@dataclass
class MovingDataOptions:
    """The moving-target dataset (Expert-labelled on the next step, cached)."""

    n_scenes: int = 1000  # episodes generated (60/20/20 train/val/test)
    n_robots: int = 20  # robots per episode
    seed: int = 0  # dataset seed
    chunk: int = 500  # episodes labelled at a time (part of the cache key)
    cache_dir: str | None = None  # cache folder (None: in memory only)


@dataclass
class RegimeOptions:
    """``conf/regime/<name>.yaml``; a stage left ``None`` is not part of the regime."""

    name: str = "frozen"  # separate | joint | frozen
    data: MovingDataOptions = field(default_factory=MovingDataOptions)
    pretrain: StageOptions | None = None  # planner on ground-truth next-step maps
    map_train: StageOptions | None = None  # DMP on the weighted map loss
    action_train: StageOptions | None = None  # the chain on the action loss
    eval_scenes: int | None = None  # test episodes scored (None: the whole test split)
    eval_batch_size: int = 16  # episodes per planner call while scoring


@dataclass
class DMPOptions:
    """``conf/mapper/dmp.yaml``."""

    name: str = "dmp"
    channels: list[int] = field(default_factory=lambda: [8, 16, 4, 2])  # conv output channels
    kernel_size: int = 3  # conv kernel side (same padding)
    loss_weights: list[float] = field(default_factory=lambda: [1.0, 10.0])  # free : occupied
    threshold: float = 0.5  # DMP + DG: a cell is a believed target above this probability
    crop: bool = True  # run the DMP on the window's box only (exact inside the window, faster)


def _build(cls, node: Any, where: str):
    """Dataclass ``cls`` from a mapping; unknown keys raise naming ``where.key``."""
    from .configs import check_keys, plain_dict

    d = plain_dict(node)
    d.pop("_target_", None)
    check_keys(d, cls, where)
    nested = {"data": MovingDataOptions}
    stages = {"pretrain", "map_train", "action_train"}
    for k, v in list(d.items()):
        if k in nested and v is not None:
            d[k] = _build(nested[k], v, f"{where}.{k}")
        elif k in stages and v is not None:
            d[k] = _build(StageOptions, v, f"{where}.{k}")
    return cls(**d)


def regime_options(node: Any) -> RegimeOptions:
    """:class:`RegimeOptions` from a ``regime`` node; checks the name and the stages it needs."""
    opts = _build(RegimeOptions, node, "regime")
    needs = {
        "separate": ("pretrain", "map_train"),
        "joint": ("action_train",),
        "frozen": ("action_train",),
    }
    if opts.name not in needs:
        raise ValueError(f"regime.name={opts.name!r} is unknown; allowed: {list(REGIMES)}")
    missing = [s for s in needs[opts.name] if getattr(opts, s) is None]
    if missing:
        raise ValueError(f"regime={opts.name} needs stage(s) {[f'regime.{s}' for s in missing]}")
    return opts


def dmp_options(node: Any) -> DMPOptions:
    """:class:`DMPOptions` from a ``mapper`` node (``name: dmp``)."""
    opts = _build(DMPOptions, node, "mapper")
    if opts.name != "dmp":
        raise ValueError(f"mapper.name={opts.name!r}: regimes train the DMP (mapper=dmp)")
    if len(opts.loss_weights) != 2:
        raise ValueError(f"mapper.loss_weights={opts.loss_weights} must be [free, occupied]")
    return opts


# ---------------------------------------------------------------------------------------------
# what a regime works with


@dataclass
class RegimeContext:
    """Everything a regime function needs; built by :func:`run_regime` (or by hand, in tests)."""

    world: WorldConfig
    data: MovingDataset
    options: RegimeOptions
    dmp_options: DMPOptions
    make_planner: Callable[[], nn.Module]  # a fresh, untrained D2CoPlan
    output_dir: Path
    seed: int = 0
    logger: str = "csv"
    progress: bool = False
    resume: bool = False
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))
    pretrained_planner: nn.Module | None = None  # reused by ``frozen`` instead of pre-training
    timings: dict[str, float] = field(default_factory=dict)
    stages: dict[str, dict[str, Any]] = field(default_factory=dict)

    def make_dmp(self) -> DMP:
        """A fresh DMP for the world's history length."""
        o = self.dmp_options
        window = self.world.step + self.world.sensing_range if o.crop else None
        return DMP(self.world.history, o.channels, o.kernel_size, window=window).to(self.device)

    def split(self, name: str, limit: int | None) -> torch.Tensor:
        idx = self.data.split(name)
        return idx if limit is None else idx[: max(1, int(limit))]


@dataclass
class Trained:
    """A regime's result: the DMP and the planner to compose."""

    dmp: DMP
    planner: nn.Module


# ---------------------------------------------------------------------------------------------
# losses: ``loss_fn(batch) -> (mean loss, n_correct, n_total)``


def truth_action_loss(planner: nn.Module):
    """Action cross-entropy of ``planner`` on the ground-truth next-step maps (``batch.target_map``)."""

    def loss_fn(batch):
        return _ce(planner(_with_x(batch, batch.target_map)), batch.y)

    return loss_fn


def chain_action_loss(chain: DMPPlanner):
    """Unweighted action cross-entropy of DMP -> planner against the Expert labels."""

    def loss_fn(batch):
        return _ce(chain(batch), batch.y)

    return loss_fn


def map_loss(dmp: DMP, weights: tuple[float, float]):
    """Weighted (free:occupied) cross-entropy of the DMP's logits vs the next-step local map, inside
    each robot's window; "correct" counts window cells classified right at probability 0.5."""

    def loss_fn(batch):
        logits = dmp(batch.x, batch.pos.long())
        loss = weighted_map_loss(logits, batch.target_map, weights, mask=batch.window)
        with torch.no_grad():
            pred = logits[:, 1:2] > logits[:, 0:1]
            right = (pred == (batch.target_map > 0)) & batch.window
        return loss, int(right.sum()), int(batch.window.sum())

    return loss_fn


def _with_x(batch, x: torch.Tensor):
    out = copy.copy(batch)
    out.x = x
    return out


def _ce(logits: torch.Tensor, y: torch.Tensor):
    loss = F.cross_entropy(logits, y)
    return loss, int((logits.argmax(-1) == y).sum()), int(y.numel())


# ---------------------------------------------------------------------------------------------
# stages


def _fit(ctx: RegimeContext, stage: str, model: nn.Module, loss_fn, opts: StageOptions, **kw):
    from .training import TrainOptions, fit

    train_idx = ctx.split("train", opts.train_scenes)
    val_idx = ctx.split("val", opts.val_scenes)
    bs = int(opts.batch_size)
    t0 = time.perf_counter()
    result = fit(
        model,
        loss_fn,
        lambda g: ctx.data.batches(train_idx, bs, shuffle=True, generator=g),
        lambda: ctx.data.batches(val_idx, bs),
        TrainOptions(
            epochs=opts.epochs,
            lr=opts.lr,
            weight_decay=opts.weight_decay,
            lr_min=opts.lr_min,
            seed=ctx.seed,
            resume=ctx.resume,
            logger=ctx.logger,
            progress=ctx.progress,
            batch_size=bs,
        ),
        ctx.output_dir / stage,
        device=ctx.device,
        **kw,
    )
    ctx.timings[f"{stage}_s"] = time.perf_counter() - t0
    ctx.stages[stage] = {
        "best_val_loss": result.best_val_loss,
        "best_epoch": result.best_epoch,
        "epochs": opts.epochs,
        "n_train": len(train_idx),
        "n_val": len(val_idx),
        "final_val_accuracy": result.history[-1]["val_accuracy"] if result.history else math.nan,
    }
    return result


def pretrain_planner(ctx: RegimeContext) -> nn.Module:
    """Planner parameters <- action cross-entropy on ground-truth next-step maps."""
    torch.manual_seed(ctx.seed)
    planner = ctx.make_planner().to(ctx.device)
    _fit(ctx, "pretrain", planner, truth_action_loss(planner), ctx.options.pretrain)
    return planner


def train_dmp_on_maps(ctx: RegimeContext) -> DMP:
    """DMP parameters <- weighted map cross-entropy (the planner is not involved)."""
    torch.manual_seed(ctx.seed + 1)
    dmp = ctx.make_dmp()
    weights = tuple(float(w) for w in ctx.dmp_options.loss_weights)
    _fit(ctx, "map_train", dmp, map_loss(dmp, weights), ctx.options.map_train)
    return dmp


def freeze(module: nn.Module) -> nn.Module:
    """No gradient, eval mode (no dropout): the module is a fixed function from here on. Left-over
    gradients of its own training are dropped, so any gradient seen later is a leak."""
    module.requires_grad_(False)
    for p in module.parameters():
        p.grad = None
    return module.eval()


def separate(ctx: RegimeContext) -> Trained:
    """Planner on ground-truth maps; DMP on the map loss; composed afterwards."""
    planner = ctx.pretrained_planner
    if planner is None:
        planner = pretrain_planner(ctx)
    dmp = train_dmp_on_maps(ctx)
    return Trained(dmp, planner)


def joint(ctx: RegimeContext) -> Trained:
    """DMP and planner from scratch, all their parameters <- the action loss through the chain."""
    if ctx.pretrained_planner is not None:
        log.warning("regime=joint trains the planner from scratch: planner.checkpoint is ignored")
    torch.manual_seed(ctx.seed)
    planner = ctx.make_planner().to(ctx.device)
    torch.manual_seed(ctx.seed + 1)
    chain = DMPPlanner(ctx.make_dmp(), planner)
    _fit(ctx, "action_train", chain, chain_action_loss(chain), ctx.options.action_train)
    return Trained(chain.dmp, chain.planner)


def frozen(ctx: RegimeContext) -> Trained:
    """Planner pre-trained (or given) then frozen; DMP parameters only <- the action loss."""
    planner = ctx.pretrained_planner
    if planner is None:
        if ctx.options.pretrain is None:
            raise ValueError("regime=frozen without planner.checkpoint needs regime.pretrain")
        planner = pretrain_planner(ctx)
    freeze(planner)
    torch.manual_seed(ctx.seed + 1)
    chain = DMPPlanner(ctx.make_dmp(), planner)
    _fit(
        ctx,
        "action_train",
        chain,
        chain_action_loss(chain),
        ctx.options.action_train,
        params=list(chain.dmp.parameters()),
        train_modules=[chain.dmp],
    )
    return Trained(chain.dmp, planner)


REGIME_FUNCTIONS: dict[str, Callable[[RegimeContext], Trained]] = {
    "separate": separate,
    "joint": joint,
    "frozen": frozen,
}


# ---------------------------------------------------------------------------------------------
# scoring


@torch.no_grad()
def score(
    ctx: RegimeContext, trained: Trained, index: torch.Tensor | None = None
) -> tuple[dict[str, float], dict[str, list[float]]]:
    """Coverage of Oracle + Expert, DMP + DG, DMP + D2CoPlan (and Oracle + D2CoPlan) on test
    episodes, their ratios to Oracle + Expert (mean over episodes of the per-episode ratio), the
    map's weighted cross-entropy and IoU inside the windows, and DMP + D2CoPlan's accuracy vs
    Expert. Returns ``(metrics, per-episode coverage lists)``."""
    from .mappers import DMPMapper, MappedPlanner, OracleMapper
    from .planners import DecentralizedGreedy, Expert

    world, o = ctx.world, ctx.dmp_options
    if index is None:
        index = ctx.split("test", ctx.options.eval_scenes)
    dmp, planner = trained.dmp.eval(), trained.planner.eval()
    chain = DMPPlanner(dmp, planner)
    oracle, dmp_mapper = OracleMapper(world), DMPMapper(dmp, world, o.threshold)
    bs = int(ctx.options.eval_batch_size)
    methods = {
        "oracle_expert": MappedPlanner(oracle, Expert(world), world, bs),
        "dmp_dg": MappedPlanner(dmp_mapper, DecentralizedGreedy(world), world, bs),
        "dmp_d2coplan": MappedPlanner(dmp_mapper, planner, world, bs),
        "oracle_d2coplan": MappedPlanner(oracle, planner, world, bs),
    }
    per: dict[str, list[float]] = {k: [] for k in methods}
    weights = tuple(float(w) for w in o.loss_weights)
    ce_num = ce_den = 0.0
    inter = union = correct = total = 0
    for i in range(0, len(index), bs):
        idx = index[i : i + bs]
        ep = ctx.data.episodes(idx)
        truth = ep.next_scenes
        for name, planner_fn in methods.items():
            per[name] += coverage(world, truth, planner_fn(ep)).tolist()
        batch = _to_device(next(ctx.data.batches(idx, len(idx))), ctx.device)
        logits = dmp(batch.x, batch.pos.long())
        w = torch.tensor(weights, device=logits.device)[(batch.target_map > 0).long()]
        den = float((w * batch.window).sum())
        if den > 0:
            ce_num += (
                float(weighted_map_loss(logits, batch.target_map, weights, batch.window)) * den
            )
            ce_den += den
        prob = torch.softmax(logits, 1)[:, 1:2]
        a, b = map_iou(prob, batch.target_map, o.threshold, batch.window)
        inter, union = inter + a, union + b
        pred = chain(batch).argmax(-1)
        correct += int((pred == batch.y).sum())
        total += int(batch.y.numel())
    oracle_cov = torch.tensor(per["oracle_expert"], dtype=torch.float64).clamp_min(1)
    m: dict[str, float] = {"n_test_scored": len(index)}
    for name, vals in per.items():
        c = torch.tensor(vals, dtype=torch.float64)
        m[f"coverage_{name}"] = float(c.mean())
        m[f"ratio_{name}"] = float((c / oracle_cov).mean())
    m["map_weighted_ce"] = ce_num / ce_den if ce_den else math.nan
    m["map_iou"] = inter / union if union else 1.0
    m["accuracy_dmp_d2coplan"] = correct / max(1, total)
    return m, per


def _to_device(batch, device: torch.device):
    return batch.to(device) if device.type != "cpu" else batch


# ---------------------------------------------------------------------------------------------
# the entry point


def _make_planner_factory(cfg) -> Callable[[], nn.Module]:
    from .configs import d2coplan_kwargs, world_config

    kwargs = d2coplan_kwargs(cfg.planner, world_config(cfg.world))

    def make() -> nn.Module:
        from .nn import D2CoPlan

        return D2CoPlan(**kwargs)

    return make


def load_planner(path: str | Path, world: WorldConfig) -> nn.Module:
    """A trained D2CoPlan from ``path`` (``planner.pt`` of ``python -m d2coplan.train``)."""
    from .nn.checkpoint import load_model

    model, extra = load_model(path)
    extra = extra or {}
    saved = extra.get("world", extra.get("world_config", {}))
    for key in ("grid", "step", "sensing_range"):
        if key in saved and saved[key] != getattr(world, key):
            raise ValueError(
                f"planner.checkpoint {path} was trained with world.{key}={saved[key]}, "
                f"this run has {getattr(world, key)}"
            )
    return model


def save_trained(ctx: RegimeContext, trained: Trained) -> dict[str, str]:
    """``dmp.pt`` (state dict + constructor args) and ``planner.pt`` in the output dir."""
    d = trained.dmp
    dmp_path = ctx.output_dir / DMP_FILE
    atomic_save(
        {
            "model": d.state_dict(),
            "kwargs": {
                "in_channels": d.in_channels,
                "channels": list(d.channels),
                "kernel_size": d.kernel_size,
                "window": d.window,
            },
            "world": ctx.world.to_dict(),
            "mapper": dataclasses.asdict(ctx.dmp_options),
        },
        dmp_path,
    )
    paths = {"dmp_checkpoint": str(dmp_path)}
    from .nn.checkpoint import save_checkpoint

    planner_path = ctx.output_dir / PLANNER_FILE
    world = ctx.world.to_dict()
    save_checkpoint(planner_path, trained.planner, {"world": world, "world_config": world})
    paths["planner_checkpoint"] = str(planner_path)
    return paths


def load_dmp(path: str | Path) -> DMP:
    """A DMP saved by :func:`save_trained`."""
    blob = torch.load(path, map_location="cpu", weights_only=True)
    dmp = DMP(**blob["kwargs"])
    dmp.load_state_dict(blob["model"])
    return dmp


def context_from_cfg(
    cfg, output_dir: str | Path, data: MovingDataset | None = None
) -> RegimeContext:
    """A :class:`RegimeContext` from a full Hydra config (world, planner, mapper, regime, train);
    ``data`` reuses an already loaded dataset instead of ``regime.data``."""
    from .configs import resolve_path, world_config

    if cfg.planner.name != "gnn":
        raise ValueError(
            f"mapper=dmp trains the learned planner: use planner=gnn (got planner={cfg.planner.name})"
        )
    world = moving_config(world_config(cfg.world))
    opts = regime_options(cfg.regime)
    mopts = dmp_options(cfg.mapper)
    train = cfg.get("train") or {}
    if train.get("threads"):
        torch.set_num_threads(int(train.threads))
    device_name = str(cfg.get("device", "cpu"))
    if device_name == "auto":
        device_name = "cuda" if torch.cuda.is_available() else "cpu"
    d = opts.data
    t0 = time.perf_counter()
    if data is None:
        data, _, _ = load_or_generate_moving(
            world,
            d.n_scenes,
            d.n_robots,
            d.seed,
            cache_dir=resolve_path(d.cache_dir),
            chunk=d.chunk,
            progress=bool(train.get("progress", False)),
        )
    ctx = RegimeContext(
        world=world,
        data=data,
        options=opts,
        dmp_options=mopts,
        make_planner=_make_planner_factory(cfg),
        output_dir=Path(output_dir),
        seed=int(cfg.get("seed", 0)),
        logger=str(train.get("logger", "csv")),
        progress=bool(train.get("progress", False)),
        resume=bool(train.get("resume", False)),
        device=torch.device(device_name),
    )
    ctx.timings["data_s"] = time.perf_counter() - t0
    for split in ("train", "val", "test"):
        if len(data.split(split)) == 0:
            raise ValueError(f"regime.data.n_scenes={d.n_scenes} leaves an empty {split} split")
    ckpt = cfg.planner.get("checkpoint")
    if ckpt:
        ctx.pretrained_planner = load_planner(resolve_path(ckpt), world).to(ctx.device)
    return ctx


def run_context(ctx: RegimeContext) -> tuple[dict[str, Any], Trained, dict[str, list[float]]]:
    """Run the regime of ``ctx``, score it, write ``metrics.json`` (+ per-episode coverage)."""
    ctx.output_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    name = ctx.options.name
    trained = REGIME_FUNCTIONS[name](ctx)
    t1 = time.perf_counter()
    metrics, per = score(ctx, trained)
    ctx.timings["score_s"] = time.perf_counter() - t1
    ctx.timings["regime_s"] = t1 - t0
    last_stage = "action_train" if "action_train" in ctx.stages else "map_train"
    out: dict[str, Any] = {"regime": name, **metrics}
    out["val_loss"] = ctx.stages.get(last_stage, {}).get("best_val_loss", math.nan)
    out["stages"] = ctx.stages
    out["timings"] = ctx.timings
    out["planner_pretrained_elsewhere"] = ctx.pretrained_planner is not None
    out["scale"] = {
        "grid": ctx.world.grid,
        "n_scenes": len(ctx.data),
        "n_robots": ctx.data.n_robots,
        "n_test": len(ctx.data.split("test")),
        "shared_velocity": ctx.world.shared_velocity,
        "max_speed": ctx.world.max_speed,
        "history": ctx.world.history,
        "threads": torch.get_num_threads(),
        "device": str(ctx.device),
    }
    out.update(save_trained(ctx, trained))
    atomic_write_json(out, ctx.output_dir / METRICS_FILE)
    atomic_write_text(json.dumps(per) + "\n", ctx.output_dir / PER_SCENE_FILE)
    return out, trained, per


def run_regime(cfg, output_dir: str | Path) -> dict[str, Any]:
    """``python -m d2coplan.train mapper=dmp regime=<name>``: train, score, write ``metrics.json``."""
    ctx = context_from_cfg(cfg, output_dir)
    metrics, _, _ = run_context(ctx)
    log.info("regime %s: %s", ctx.options.name, format_metrics(metrics))
    return metrics


def format_metrics(m: dict[str, Any]) -> str:
    """One-line summary of a regime's headline numbers."""
    keys = (
        "coverage_oracle_expert",
        "coverage_dmp_dg",
        "coverage_dmp_d2coplan",
        "ratio_dmp_dg",
        "ratio_dmp_d2coplan",
        "map_weighted_ce",
        "map_iou",
    )
    return ", ".join(f"{k}={m[k]:.4g}" for k in keys if isinstance(m.get(k), float | int))

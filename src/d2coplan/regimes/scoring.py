"""Scoring a regime: Oracle + Expert, DMP + DG and DMP + D2CoPlan on the same test episodes."""

from __future__ import annotations

import math

import torch

from ..mappers import DMPMapper, MappedPlanner, OracleMapper
from ..mappers import build as build_mapper
from ..nn.dmp import DMPPlanner, map_iou, weighted_map_loss
from ..planners import make_planner
from ..world import coverage
from .base import RegimeContext, Trained


@torch.no_grad()
def score(
    ctx: RegimeContext, trained: Trained, index: torch.Tensor | None = None
) -> tuple[dict[str, float], dict[str, list[float]]]:
    """Coverage of Oracle + Expert, DMP + DG, DMP + D2CoPlan (and Oracle + D2CoPlan) on test
    episodes (target counts at the next step: a cell holding k targets adds k), their ratios to Oracle + Expert (mean over episodes of the per-episode ratio), the
    map's weighted cross-entropy and IoU inside the windows (on occupancy), and DMP + D2CoPlan's accuracy vs
    Expert. Returns ``(metrics, per-episode coverage lists)``."""

    world, o = ctx.world, ctx.dmp_options
    if index is None:
        index = ctx.split("test", ctx.options.eval_scenes)
    if trained.dmp is None:
        return _score_fixed_mapper(ctx, trained, index)
    dmp, planner = trained.dmp.eval(), trained.planner.eval()
    chain = DMPPlanner(dmp, planner)
    bs = int(ctx.options.eval_batch_size)
    threshold = dg_threshold(ctx, dmp) if ctx.options.dg_thresholds else float(o.threshold)
    oracle, dmp_mapper = OracleMapper(world), DMPMapper(dmp, world, threshold)
    methods = _methods(world, oracle, dmp_mapper, planner, bs)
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
    m = _coverage_metrics(per, len(index))
    m["map_weighted_ce"] = ce_num / ce_den if ce_den else math.nan
    m["map_iou"] = inter / union if union else 1.0
    m["accuracy_dmp_d2coplan"] = correct / max(1, total)
    m["dg_threshold"] = threshold
    return m, per


@torch.no_grad()
def dg_threshold(ctx: RegimeContext, dmp) -> float:
    """The value of ``regime.dg_thresholds`` at which DG on the DMP's belief covers the most
    next-step targets over the validation episodes (ties: the first listed)."""
    world, bs = ctx.world, int(ctx.options.eval_batch_size)
    index = ctx.split("val", None)
    dg, mapper = make_planner("dg", world), DMPMapper(dmp, world)
    thresholds = [float(t) for t in ctx.options.dg_thresholds]
    totals = [0.0] * len(thresholds)
    for i in range(0, len(index), bs):  # the DMP runs once per batch, DG once per threshold
        ep = ctx.data.episodes(index[i : i + bs])
        for j, scenes in enumerate(mapper.beliefs(ep, thresholds)):
            totals[j] += float(coverage(world, ep.next_scenes, dg(scenes)).double().sum())
    best = max(range(len(thresholds)), key=lambda j: (totals[j], -j))  # ties: the first listed
    return thresholds[best]


def _score_fixed_mapper(
    ctx: RegimeContext, trained: Trained, index: torch.Tensor
) -> tuple[dict[str, float], dict[str, list[float]]]:
    """:func:`score` for a registered mapper without parameters (built by its registry entry):
    the same four compositions on the same test episodes; no map loss (``nan``); the accuracy of
    mapper + D2CoPlan against the Expert's labels."""
    world = ctx.world
    planner = trained.planner.eval()
    mapper = build_mapper(ctx.dmp_options, world)
    oracle = OracleMapper(world)
    bs = int(ctx.options.eval_batch_size)
    methods = _methods(world, oracle, mapper, planner, bs)
    per: dict[str, list[float]] = {k: [] for k in methods}
    correct = total = 0
    for i in range(0, len(index), bs):
        idx = index[i : i + bs]
        ep = ctx.data.episodes(idx)
        for name, planner_fn in methods.items():
            acts = planner_fn(ep)
            per[name] += coverage(world, ep.next_scenes, acts).tolist()
            if name == "dmp_d2coplan":
                labels = ctx.data.actions(idx)
                correct += int((acts == labels).sum())
                total += int(labels.numel())
    m = _coverage_metrics(per, len(index))
    m["map_weighted_ce"] = m["map_iou"] = math.nan
    m["accuracy_dmp_d2coplan"] = correct / max(1, total)
    return m, per


def _methods(world, oracle, mapper, planner, bs: int) -> dict[str, MappedPlanner]:
    """The four compositions every regime is scored on (``dmp_*``: the regime's mapper)."""
    return {
        "oracle_expert": MappedPlanner(oracle, make_planner("expert", world), world, bs),
        "dmp_dg": MappedPlanner(mapper, make_planner("dg", world), world, bs),
        "dmp_d2coplan": MappedPlanner(mapper, planner, world, bs),
        "oracle_d2coplan": MappedPlanner(oracle, planner, world, bs),
    }


def _coverage_metrics(per: dict[str, list[float]], n: int) -> dict[str, float]:
    """Mean coverage and mean per-episode ratio to Oracle + Expert of every composition."""
    oracle_cov = torch.tensor(per["oracle_expert"], dtype=torch.float64).clamp_min(1)
    m: dict[str, float] = {"n_test_scored": n}
    for name, vals in per.items():
        c = torch.tensor(vals, dtype=torch.float64)
        m[f"coverage_{name}"] = float(c.mean())
        m[f"ratio_{name}"] = float((c / oracle_cov).mean())
    return m


def _to_device(batch, device: torch.device):
    return batch.to(device) if device.type != "cpu" else batch

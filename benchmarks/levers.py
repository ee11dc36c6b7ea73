"""Screen training-recipe levers for D2CoPlan at equal CPU time; coverage/Expert vs DG on one test set.

Every run scores the test split (1 600 scenes) of the default dataset (8 000 scenes of 20 robots,
seed 0, chunk 2 000: the scenes ``python -m d2coplan.train`` scores), with the same logic as
``d2coplan.evaluation.score_test``. Training scenes are either that dataset's train split or fresh
Expert-labelled scenes (``--fresh``: a new draw of ``--train-scenes`` scenes every epoch, seeds
disjoint from the test data). One line of JSON per run is appended to ``--out``.

    PYTHONPATH=src python benchmarks/levers.py --name counts_offset --encoder counts \
        --layer offset --edges overlap --epochs 12 --threads 1
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import time
from pathlib import Path
from typing import Any

import torch

from d2coplan.data import load_or_generate
from d2coplan.data.dataset import generate
from d2coplan.evaluation import score_test
from d2coplan.nn import D2CoPlan, GraphFilter
from d2coplan.nn.counts import CountEncoder, PairOverlaps
from d2coplan.nn.greedy_conv import GreedyConv
from d2coplan.nn.offset_conv import OffsetConv
from d2coplan.nn.perf import keep_freed_memory
from d2coplan.training import TrainConfig, fit, planner_loss
from d2coplan.world import WorldConfig

CACHE = Path(__file__).resolve().parents[1] / ".cache" / "d2coplan"


def build(args: argparse.Namespace, world: WorldConfig) -> D2CoPlan:
    """The D2CoPlan variant named by ``args`` (encoder, edge features, graph layer, widths)."""
    feats = [int(f) for f in args.features.split(",")]
    kw: dict[str, Any] = {
        "grid": world.grid,
        "step": world.step,
        "sensing_range": world.sensing_range,
        "comm_range": world.comm_range,
        "gnn_features": feats,
        "k_hops": args.k_hops,
        "dropout": args.dropout,
        "head_hidden": [int(h) for h in args.head_hidden.split(",") if h],
    }
    if args.encoder in ("crop", "full"):
        kw["encoder"] = args.encoder
        kw["encoder_dropout"] = args.encoder_dropout
    else:
        cnn = [4, 8, 16] if args.encoder == "counts+cnn" else []
        kw["encoder"] = functools.partial(
            CountEncoder,
            arm_splits=args.arm_splits,
            center_splits=args.center_splits,
            cnn_channels=cnn,
            dropout=args.encoder_dropout,
        )
    overlaps = args.edges == "overlap"
    width = PairOverlaps(world.step, world.sensing_range, overlaps=overlaps).out_features
    if args.layer in ("offset", "greedy"):
        kw["edges"] = functools.partial(PairOverlaps, overlaps=overlaps)
        aggr = args.aggr.split(",")
        cls = OffsetConv if args.layer == "offset" else GreedyConv
        kw["layer"] = functools.partial(
            cls, edge_dim=width, hidden=args.hidden or None, aggr=aggr if len(aggr) > 1 else aggr[0]
        )
    else:
        kw["layer"] = GraphFilter
    return D2CoPlan(**kw)


def parser() -> argparse.ArgumentParser:
    """Command-line options of one lever run."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--name", required=True)
    p.add_argument("--encoder", default="crop", choices=["crop", "full", "counts", "counts+cnn"])
    p.add_argument("--layer", default="gf", choices=["gf", "offset", "greedy"])
    p.add_argument("--edges", default="offset", choices=["offset", "overlap"])
    p.add_argument("--aggr", default="sum")
    p.add_argument("--features", default="512,128")
    p.add_argument("--hidden", type=int, default=0)
    p.add_argument("--head-hidden", default="")
    p.add_argument("--k-hops", type=int, default=1)
    p.add_argument("--arm-splits", type=int, default=4)
    p.add_argument("--center-splits", type=int, default=3)
    p.add_argument("--dropout", type=float, default=0.2)
    p.add_argument("--encoder-dropout", type=float, default=0.2)
    p.add_argument("--epochs", type=int, default=12)
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--lr", type=float, default=5e-3)
    p.add_argument("--weight-decay", type=float, default=1e-5)
    p.add_argument("--train-scenes", type=int, default=0, help="0: the default train split")
    p.add_argument("--fresh", action="store_true", help="new scenes every epoch")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--loss", default="cross_entropy", choices=["cross_entropy", "regret"])
    p.add_argument("--ce-weight", type=float, default=0.2, help="--loss regret: CE weight")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--eval-trials", type=int, default=0, help="0: the whole test split")
    p.add_argument("--out", default="benchmarks/results/levers.jsonl")
    p.add_argument("--save", default="", help="write the trained model's checkpoint here")
    return p


def main() -> None:
    args = parser().parse_args()

    keep_freed_memory()
    torch.set_num_threads(args.threads)
    t0, c0 = time.perf_counter(), time.process_time()
    world = WorldConfig()
    ds, _, _ = load_or_generate(
        world, 8000, 20, seed=0, cache_dir=CACHE, chunk=2000, progress=False
    )
    regret = args.loss == "regret"
    if regret:  # the Expert's per-action gains, for the loss and its validation value
        ds = ds.with_gains()
    train_idx, val_idx, test_idx = (ds.split(s) for s in ("train", "val", "test"))
    n_train = args.train_scenes or len(train_idx)
    pools: list = []
    if args.fresh or args.train_scenes:
        n_pools = args.epochs if args.fresh else 1
        for e in range(n_pools):  # the fresh_data stream never meets the test data
            pools.append(generate(world, n_train, 20, seed=0, chunk=2000, progress=False,
                                  purpose="fresh_data", first_chunk=e * 64, gains=regret))  # fmt: skip
    t_data = time.perf_counter() - t0

    torch.manual_seed(args.seed)
    model = build(args, world)
    n_params = sum(q.numel() for q in model.parameters())
    epoch_box = [0]

    def train_batches(g: torch.Generator):
        if not pools:
            yield from ds.batches(train_idx, args.batch, shuffle=True, generator=g)
            return
        pool = pools[epoch_box[0] % len(pools)]
        epoch_box[0] += 1
        yield from pool.batches(torch.arange(len(pool)), args.batch, shuffle=True, generator=g)

    opts = TrainConfig(
        epochs=args.epochs,
        lr=args.lr,
        weight_decay=args.weight_decay,
        logger="none",
        progress=False,
        loss=args.loss,
        ce_weight=args.ce_weight,
    )
    result = fit(
        model,
        planner_loss(model, opts),
        train_batches,
        lambda: ds.batches(val_idx, 64),
        opts,
        None,
        seed=args.seed,
        callbacks=[
            lambda e, r: print(
                f"[{args.name}] epoch {e} train {r['train_loss']:.4f}/{r['train_accuracy']:.3f} "
                f"val {r['val_loss']:.4f}/{r['val_accuracy']:.3f} {r['epoch_s']:.1f}s",
                flush=True,
            )
        ],
    )
    t_train = time.perf_counter() - t0 - t_data
    scored = test_idx if not args.eval_trials else test_idx[: args.eval_trials]
    m = score_test(model, world, ds, scored, 256, torch.device("cpu"), args.seed)
    wall = time.perf_counter() - t0
    rec = {
        "name": args.name,
        "args": vars(args),
        "n_params": n_params,
        "threads": torch.get_num_threads(),
        "data_s": round(t_data, 1),
        "train_s": round(t_train, 1),
        "wall_s": round(wall, 1),
        "cpu_s": round(time.process_time() - c0, 1),
        "loadavg_end": [round(v, 2) for v in os.getloadavg()],
        "best_epoch": result.best_epoch,
        "val_loss": result.best_val_loss,
        "robot_samples": n_train * 20 * args.epochs,
        **{
            k: m[k]
            for k in ("test_accuracy", "coverage_ratio_vs_expert", "dg_coverage_ratio_vs_expert")
        },
    }
    print(json.dumps(rec), flush=True)
    if args.save:
        from d2coplan.nn import save_checkpoint

        save_checkpoint(args.save, model, {"world": world.to_dict(), "levers": vars(args)})
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("a") as f:
        f.write(json.dumps(rec) + "\n")


if __name__ == "__main__":
    main()

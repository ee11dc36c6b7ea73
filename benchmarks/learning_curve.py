"""Learning curve: coverage/Expert against training robot-samples, paper full-map encoder vs recipe.

Each variant trains on fresh Expert-labelled scenes (``--scenes`` per epoch, seeds disjoint from the
test data) and, after every epoch, scores ``--eval-trials`` scenes of the default test split (the
scenes ``python -m d2coplan.train`` scores) with ``d2coplan.evaluation.score_test``. The cosine schedule
spans ``--epochs``, so every point is a model in the middle of one run, not a finished run of that
length. One JSON line per (variant, epoch) goes to ``--out``.

    PYTHONPATH=src python benchmarks/learning_curve.py --epochs 8 --scenes 500 --threads 1
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from d2coplan.data import load_or_generate
from d2coplan.data.dataset import generate
from d2coplan.evaluation import score_test
from d2coplan.nn.perf import keep_freed_memory
from d2coplan.training import TrainConfig, cross_entropy_loss, fit
from d2coplan.world import WorldConfig
from levers import CACHE, build, parser  # benchmarks/ is on sys.path when run as a script

VARIANTS = {
    "full (paper encoder, graph filter)": ["--encoder", "full", "--layer", "gf"],
    "crop (today's default)": ["--encoder", "crop", "--layer", "gf"],
    "recipe (counts + GreedyConv)": [
        "--encoder", "counts", "--layer", "greedy", "--edges", "overlap",
        "--features", "256,128", "--hidden", "128",
    ],
}  # fmt: skip


def plot(jsonl: Path, png: Path) -> None:
    """Coverage/Expert against robot-samples, one line per variant, DG as a dashed line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [json.loads(line) for line in jsonl.read_text().splitlines() if line.strip()]
    fig, ax = plt.subplots(figsize=(6, 4))
    for name in dict.fromkeys(r["variant"] for r in rows):
        pts = sorted(
            (r["robot_samples"], r["coverage_ratio_vs_expert"])
            for r in rows
            if r["variant"] == name
        )
        ax.plot(*zip(*pts, strict=True), marker="o", label=name)
    ax.axhline(rows[-1]["dg_coverage_ratio_vs_expert"], ls="--", c="k", label="DG")
    ax.set_xscale("log")
    ax.set_xlabel("training robot-samples")
    ax.set_ylabel("coverage / Expert (test)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=120)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--epochs", type=int, default=8)
    p.add_argument("--scenes", type=int, default=500, help="fresh training scenes per epoch")
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--eval-trials", type=int, default=400)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--only", default="", help="comma-separated substrings of variant names")
    p.add_argument("--out", default="benchmarks/results/learning_curve.jsonl")
    p.add_argument("--plot-only", action="store_true", help="only redraw the PNG from --out")
    args = p.parse_args()
    if args.plot_only:
        plot(Path(args.out), Path(args.out).with_suffix(".png"))
        return
    keep_freed_memory()
    torch.set_num_threads(args.threads)
    world = WorldConfig()
    ds, _, _ = load_or_generate(
        world, 8000, 20, seed=0, cache_dir=CACHE, chunk=2000, progress=False
    )
    val_idx = ds.split("val")[:400]
    test_idx = ds.split("test")[: args.eval_trials]
    pools = [
        generate(
            world,
            args.scenes,
            20,
            seed=0,
            progress=False,
            purpose="fresh_data",
            first_chunk=(1 << 20) + e * 64,
        )  # fmt: skip
        for e in range(args.epochs)
    ]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    wanted = [s for s in args.only.split(",") if s]
    for name, argv in VARIANTS.items():
        if wanted and not any(w in name for w in wanted):
            continue
        torch.manual_seed(0)
        model = build(parser().parse_args(["--name", name, *argv]), world)
        epoch_box = [0]
        t0, c0 = time.perf_counter(), time.process_time()

        def train_batches(g: torch.Generator, box=epoch_box):
            pool = pools[box[0] % len(pools)]
            box[0] += 1
            yield from pool.batches(torch.arange(len(pool)), args.batch, shuffle=True, generator=g)

        def score(epoch: int, record: dict, model=model, name=name, t0=t0, c0=c0) -> None:
            m = score_test(model, world, ds, test_idx, 256, torch.device("cpu"))
            model.train()
            rec = {
                "variant": name,
                "epoch": epoch,
                "robot_samples": epoch * args.scenes * 20,
                "wall_s": round(time.perf_counter() - t0, 1),
                "cpu_s": round(time.process_time() - c0, 1),
                "val_loss": record["val_loss"],
                "test_accuracy": m["test_accuracy"],
                "coverage_ratio_vs_expert": m["coverage_ratio_vs_expert"],
                "dg_coverage_ratio_vs_expert": m["dg_coverage_ratio_vs_expert"],
            }
            print(json.dumps(rec), flush=True)
            with out.open("a") as f:
                f.write(json.dumps(rec) + "\n")

        opts = TrainConfig(epochs=args.epochs, logger="none", progress=False)
        fit(
            model,
            cross_entropy_loss(model),
            train_batches,
            lambda: ds.batches(val_idx, 64),
            opts,
            None,
            callbacks=[score],
        )
    plot(out, out.with_suffix(".png"))


if __name__ == "__main__":
    main()

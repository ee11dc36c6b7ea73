"""Data-parallel training on this machine: 2 ranks x 1 thread against 1 rank x 2 threads.

Both runs train the default planner (the default recipe, the paper's world) on the same data
(the same cached validation and test scenes; fresh training scenes per epoch, each rank labelling
its part) with the same effective batch: one rank with batch ``2B`` against two DDP ranks (gloo) with ``B``
each, started the way a user starts them (``python -m d2coplan.train`` and ``torchrun``). The
dataset is generated first, outside the timing; then the two configurations alternate for
``--rounds`` rounds. Printed: training robot-samples/s of each (best round; scenes trained on per
epoch -- the fresh scenes of ``data.fresh_per_epoch``, labelled inside the epoch, else the train
split -- x robots x epochs / summed epoch time, read from ``last.pt``), their ratio (target >= 0.9), and both runs'
final test accuracy on the same test scenes (target: within 0.01; a rerun with the same seed is
bit-identical, so rounds only repeat the timing). 1 rank x 1 thread runs too, as the reference
of DDP's scaling efficiency (2 ranks x 1 thread / twice 1 rank x 1 thread), which contention
from other jobs distorts less than the 2-thread run. The load average is printed before every
run: on a shared machine the ratio measures the contention as much as DDP.

    python benchmarks/ddp.py [--scenes 1500] [--robots 20] [--epochs 3] [--batch 16] [--rounds 2]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from d2coplan.hydra_config import compose, load
from d2coplan.nn import read_checkpoint
from d2coplan.pipeline import load_dataset, world_of


def load_label() -> str:
    """``loadavg 1/5 min on N cores`` and whether the machine was idle."""
    one, five, _ = os.getloadavg()
    cores = os.cpu_count() or 1
    state = "idle" if one < 0.25 * cores else "UNDER LOAD (shared with other jobs)"
    return f"load average {one:.2f} (1 min) / {five:.2f} (5 min) on {cores} cores: {state}"


def train(ranks: int, threads: int, batch: int, common: list[str], out: Path) -> dict:
    """One run; returns its metrics plus ``samples_per_s`` (training scenes x robots per second)."""
    env = dict(os.environ, OMP_NUM_THREADS=str(threads), HYDRA_FULL_ERROR="1")
    for key in ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"):
        env.pop(key, None)
    head = [sys.executable, "-m", "d2coplan.train"]
    if ranks > 1:
        run = "torch.distributed.run"
        head = [sys.executable, "-m", run, "--standalone", f"--nproc_per_node={ranks}", "-m"]
        head.append("d2coplan.train")
    args = [
        *common,
        f"train.batch_size={batch}",
        f"train.threads={threads}",
        f"hydra.run.dir={out}",
    ]
    print(f"  {ranks} rank(s) x {threads} thread(s), batch {batch}; {load_label()}", flush=True)
    t0 = time.perf_counter()
    proc = subprocess.run([*head, *args], env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"run failed ({ranks} ranks):\n{proc.stderr[-3000:]}")
    metrics = json.loads((out / "metrics.json").read_text())
    history = read_checkpoint(out / "last.pt", "train_state")["state"]["history"]
    scale = metrics["scale"]
    seconds = sum(h["epoch_s"] for h in history)
    scenes = scale["train_scenes_per_epoch"]  # fresh or cached, over all ranks
    metrics["samples_per_s"] = scenes * scale["n_robots"] * len(history) / seconds
    metrics["process_wall_s"] = time.perf_counter() - t0
    return metrics


def main() -> None:
    """Run both configurations and print samples/s, the ratio and the accuracy difference."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenes", type=int, default=1500, help="dataset size (60 %% train)")
    p.add_argument("--robots", type=int, default=20)
    p.add_argument("--epochs", type=int, default=3)
    p.add_argument("--rounds", type=int, default=2, help="alternating timing rounds")
    p.add_argument("--batch", type=int, default=16, help="per-rank batch B (1 rank gets 2B)")
    p.add_argument("--val-scenes", type=int, default=64, help="validation scenes per epoch")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--cache-dir", default=None, help="dataset cache (default: a temp folder)")
    a = p.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        cache = a.cache_dir or str(Path(tmp) / "cache")
        common = [
            f"data.n_scenes={a.scenes}",
            f"data.n_robots={a.robots}",
            f"data.cache_dir={cache}",
            f"train.epochs={a.epochs}",
            f"train.val_scenes={a.val_scenes}",
            "train.progress=false",
            "train.logger=none",
            f"seed={a.seed}",
        ]
        print(
            f"{a.scenes} scenes x {a.robots} robots, {a.epochs} epochs, effective batch {2 * a.batch}"
        )
        t0 = time.perf_counter()
        run = load(compose(common))
        load_dataset(run.data, world_of(run.world), progress=False)  # both runs read this cache
        print(f"  dataset ready in {time.perf_counter() - t0:.1f} s")
        ones, twos, singles = [], [], []
        for r in range(a.rounds):
            ones.append(train(1, 2, 2 * a.batch, common, Path(tmp) / f"one{r}"))
            twos.append(train(2, 1, a.batch, common, Path(tmp) / f"two{r}"))
            singles.append(train(1, 1, 2 * a.batch, common, Path(tmp) / f"single{r}"))
        print(f"  after the runs: {load_label()}")
    one = max(ones, key=lambda m: m["samples_per_s"])
    two = max(twos, key=lambda m: m["samples_per_s"])
    single = max(singles, key=lambda m: m["samples_per_s"])
    for name, ms in (("1x2", ones), ("2x1", twos), ("1x1", singles)):
        accs = {m["test_accuracy"] for m in ms}
        rates = ", ".join(f"{m['samples_per_s']:.0f}" for m in ms)
        print(f"  {name} samples/s per round: {rates}; test accuracies seen: {sorted(accs)}")

    rows = (
        ("1 rank  x 2 threads      ", one),
        ("2 ranks x 1 thread       ", two),
        ("1 rank  x 1 thread (ref) ", single),
    )
    print(
        "\nconfiguration (best round)  batch  robot-samples/s  test accuracy  coverage/Expert  wall s"
    )
    for name, m in rows:
        s = m["scale"]
        print(
            f"{name}   {s['batch_size']:>2}x{s['world_size']}  {m['samples_per_s']:15.0f}  "
            f"{m['test_accuracy']:13.4f}  {m['coverage_ratio_vs_expert']:15.4f}  "
            f"{m['process_wall_s']:6.1f}"
        )
    ratio = two["samples_per_s"] / one["samples_per_s"]
    efficiency = two["samples_per_s"] / (2 * single["samples_per_s"])
    print(f"DDP scaling efficiency (2x1 / (2 x 1x1)): {efficiency:.3f}")
    gap = two["test_accuracy"] - one["test_accuracy"]
    same = one["scale"]["n_test_scored"] == two["scale"]["n_test_scored"]
    print(
        f"samples/s ratio (2x1 / 1x2): {ratio:.3f}  (target >= 0.9: {'met' if ratio >= 0.9 else 'MISSED'})"
    )
    print(
        f"test accuracy 2 ranks - 1 rank: {gap:+.4f} on the same {two['scale']['n_test_scored']} "
        f"test scenes{'' if same else ' (DIFFERENT test sets)'}  "
        f"(target |diff| <= 0.01: {'met' if abs(gap) <= 0.01 else 'MISSED'})"
    )


if __name__ == "__main__":
    main()

"""Big worlds: wall time and peak memory of every stage against the team size N.

    python benchmarks/scale.py [--quick] [--png docs/figures/scale.png] [--threads 1]

Two series: grids scaled so robot and target densities stay the paper's (G = 100 sqrt(N / 20),
rounded down to a multiple of 50: N = 1 000 -> G = 700), N in {20, 100, 500, 1 000, 2 000,
10 000}; and a fixed G = 100 with growing N. Stages, each on one scene: sampling, Expert
(``engine=auto``), DG (egocentric windows + cell list), D2CoPlan with the crop encoder (team call,
and per robot = team / N, the amortised share of one batched pass), a training step (batch build +
forward + backward + Adam, crop encoder, one scene) and a ``CoverageEnv`` step. Beside them, in the
same process and on the same scenes, the baselines they replace: the sequential Expert, the dense
DG (N x N adjacency, full maps per sub-problem) and the dense shift operator (cdist + eigvalsh) vs
the sparse one (cell list + Lanczos); ratios are baseline / new.

Memory: peak RSS growth during each call (RSS sampled every ~1 ms by a ``psutil`` thread, minus
the RSS before the call), with glibc's mmap threshold pinned at 64 KiB (``mallopt``) so that every
large tensor is its own mapping and leaves RSS when freed (otherwise the heap keeps the first
call's peak and later calls read as zero); the target block reports the whole evaluation's
peak RSS (``VmHWM``) in a fresh subprocess. Slopes are least-squares fits of log time on log N over 100 <= N <= 2 000.

Skipped, and said so in the table: quadratic baselines at N = 10 000 (sequential Expert, dense DG
above N = 1 000, dense shift above 2 000) and the training step at N = 10 000 (time). The env
step runs ``CoverageEnv(obs="window", graph="none")``: windows per robot and no N x N matrices
(the policies build the sparse graph from the positions), O(N W^2 + G^2) memory. The ``dmp``
stage is DMP + DG's input on a moving-target episode of the same size: the DMP on every robot's
history windows plus the union of the believed cells (``DMPMapper.belief``, O(N W^2 + G^2)); its
baseline ``dmp_dense`` runs the same DMP on ``[N, H, G, G]`` histories (skipped above 0.5 GB).
"""

from __future__ import annotations

import argparse
import ctypes
import ctypes.util
import dataclasses
import math
import os
import resource
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import psutil
import torch

from d2coplan.batch import graph_batch, scenes_to_batch
from d2coplan.mappers import MappedPlanner
from d2coplan.mappers.dmp import DMPMapper, DMPMapperConfig
from d2coplan.nn import D2CoPlan
from d2coplan.planners import DecentralizedGreedy, Expert
from d2coplan.planners.learned import LearnedPlanner
from d2coplan.world import WorldConfig, sample_scenes
from d2coplan.world.motion import sample_episodes

SCALED = (20, 100, 500, 1000, 2000, 10000)
FIXED = (20, 50, 100, 200, 500, 1000)
QUICK_SCALED = (20, 100, 500)
QUICK_FIXED = (20, 100, 200)
STAGES = ("sample", "expert", "dg", "d2coplan", "train", "env", "dmp")
BASELINES = {
    "expert": "expert_seq",
    "dg": "dg_dense",
    "graph": "graph_dense",
    "dmp": "dmp_dense",
}


def large_tensors_to_mmap() -> bool:
    """Pin glibc's mmap threshold at 64 KiB so freed large tensors leave RSS (Linux only)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        return bool(libc.mallopt(-3, 64 * 1024))  # M_MMAP_THRESHOLD
    except (OSError, AttributeError):
        return False


def scaled_grid(n: int) -> int:
    """Paper densities: ``G = 100 sqrt(N / 20)`` rounded down to a multiple of 50 (at least 100)."""
    return max(100, int(100 * math.sqrt(n / 20) // 50) * 50)


class PeakRSS:
    """Context manager: peak RSS growth (bytes) during the block, sampled by a thread."""

    def __init__(self, period: float = 0.001) -> None:
        self.proc, self.period, self.peak = psutil.Process(), period, 0

    def _run(self) -> None:
        while not self._stop.is_set():
            self.peak = max(self.peak, self.proc.memory_info().rss)
            time.sleep(self.period)

    def __enter__(self) -> PeakRSS:
        self.base = self.proc.memory_info().rss
        self.peak = self.base
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._t.join()
        self.peak = max(self.peak, self.proc.memory_info().rss)
        self.growth = self.peak - self.base


def measure(fn: Callable[[], object], repeat: int, budget: float = 3.0) -> tuple[float, int]:
    """Best wall seconds of up to ``repeat`` calls (stop early past ``budget`` s) and peak RSS growth."""
    best, peak, spent = float("inf"), 0, 0.0
    for _ in range(repeat):
        with PeakRSS() as m:
            t = time.perf_counter()
            fn()
            dt = time.perf_counter() - t
        best, peak, spent = min(best, dt), max(peak, m.growth), spent + dt
        if spent > budget:
            break
    return best, peak


def dmp_mapper(world: WorldConfig) -> DMPMapper:
    """The DMP mapper at paper sizes (cropped DMP, weights untrained: timing only)."""
    torch.manual_seed(0)
    return DMPMapperConfig().build(world)


def crop_model(grid: int) -> D2CoPlan:
    """The crop-encoder D2CoPlan at paper GNN sizes (weights untrained: timing only)."""
    torch.manual_seed(0)
    return D2CoPlan(grid=grid, encoder="crop")


def stages(n: int, g: int, quick: bool) -> dict[str, Callable[[], object] | None]:
    """The stage callables for one (N, G), baselines included; None = skipped."""
    cfg = WorldConfig(grid=g)
    scenes = sample_scenes(cfg, 1, n, torch.Generator().manual_seed(n + g))
    model = crop_model(g)
    planner = LearnedPlanner(model, cfg)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    labels = torch.randint(0, 5, (1, n), generator=torch.Generator().manual_seed(1))

    def train() -> None:
        model.train()
        batch = scenes_to_batch(cfg, scenes, labels)
        loss = torch.nn.functional.cross_entropy(model(batch), batch.y)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    env_step = None
    if n * 53 * 53 + g * g * 4 <= 0.5e9:  # windows per robot + the scene's maps, no N x N
        from tensordict import TensorDict

        from d2coplan.envs import CoverageEnv

        env = CoverageEnv(num_envs=1, n_robots=n, world=cfg, seed=0, graph="none")
        env.reset()
        act = TensorDict({("agents", "action"): labels.clone()}, batch_size=[1])

        def env_step() -> None:
            env.step(act.clone())

    win = torch.zeros(1, n, 1, 53, 53)
    moving = dataclasses.replace(cfg, moving=True)
    episodes = sample_episodes(moving, 1, n, torch.Generator().manual_seed(n + g))
    mapper = dmp_mapper(moving)
    dense_bytes = n * moving.history * g * g * 4  # the [N, H, G, G] float histories alone
    out: dict[str, Callable[[], object] | None] = {
        "sample": lambda: sample_scenes(cfg, 1, n, torch.Generator().manual_seed(0)),
        "expert": lambda: Expert(cfg)(scenes),
        "dg": lambda: DecentralizedGreedy(cfg)(scenes),
        "d2coplan": lambda: planner(scenes),
        "train": train if n <= 2000 else None,
        "env": env_step,
        "graph": lambda: graph_batch(cfg, scenes.robots, local_window=win, sparse=True),
        "dmp": lambda: mapper.belief(episodes),
        "dmp_dense": (lambda: (mapper.maps(episodes)[:, :, 0] > mapper.threshold).any(1))
        if dense_bytes <= 0.5e9
        else None,
        "expert_seq": (lambda: Expert(cfg, engine="sequential")(scenes)) if n <= 2000 else None,
        "dg_dense": (lambda: DecentralizedGreedy(cfg, dense=True)(scenes)) if n <= 1000 else None,
        "graph_dense": (lambda: graph_batch(cfg, scenes.robots, local_window=win, sparse=False))
        if n <= 2000
        else None,
    }
    return out


def slope(ns: list[int], ts: list[float]) -> float:
    """Least-squares slope of log t on log N over 100 <= N <= 2000 (nan with < 2 points)."""
    pts = [(math.log(n), math.log(t)) for n, t in zip(ns, ts, strict=True) if 100 <= n <= 2000]
    pts = [p for p in pts if math.isfinite(p[1])]
    if len(pts) < 2:
        return float("nan")
    mx = sum(p[0] for p in pts) / len(pts)
    my = sum(p[1] for p in pts) / len(pts)
    sxx = sum((p[0] - mx) ** 2 for p in pts)
    return sum((p[0] - mx) * (p[1] - my) for p in pts) / sxx


def run_series(name: str, points: list[tuple[int, int]], quick: bool) -> dict[str, dict]:
    """Time every stage at each (N, G); print one row per N; return ``{stage: {N: (s, bytes)}}``."""
    cols = (*STAGES, "graph", *BASELINES.values())
    res: dict[str, dict[int, tuple[float, int]]] = {c: {} for c in cols}
    print(f"\n## {name}: best wall ms (peak RSS growth MB); '-' = skipped")
    print(f"{'N':>6} {'G':>5} " + " ".join(f"{c:>17}" for c in cols))
    for n, g in points:
        fns = stages(n, g, quick)
        row = []
        for c in cols:
            fn = fns.get(c)
            if fn is None:
                row.append(f"{'-':>17}")
                continue
            fn()  # warm-up (first-call allocations, lazy imports)
            t, mem = measure(fn, repeat=5, budget=4.0)
            res[c][n] = (t, mem)
            row.append(f"{t * 1e3:>9.1f} ({mem / 1e6:>5.0f})")
        print(f"{n:>6} {g:>5} " + " ".join(row), flush=True)
    print(f"{'ratio':>12} " + "  ".join(_ratios(res)))
    slopes = {c: slope(list(res[c]), [v[0] for v in res[c].values()]) for c in cols}
    print(
        "log-log slope of team time over 100 <= N <= 2000: "
        + ", ".join(f"{c} {s:.2f}" for c, s in slopes.items() if math.isfinite(s))
    )
    per_robot = {n: v[0] / n for n, v in res["d2coplan"].items()}
    print(
        "D2CoPlan per robot (team call / N), us: "
        + ", ".join(f"N={n}: {t * 1e6:.0f}" for n, t in per_robot.items())
    )
    return res


def _ratios(res: dict[str, dict]) -> list[str]:
    out = []
    for new, base in BASELINES.items():
        common = [n for n in res[base] if n in res[new]]
        parts = [f"N={n}: {res[base][n][0] / res[new][n][0]:.1f}x" for n in common]
        out.append(f"{base}/{new} " + " ".join(parts))
    return out


def target_block() -> None:
    """N = 1 000 on G = 700, best of 3, at 2 threads (the target) and 1 thread, in this fresh
    process; then the whole evaluation's peak RSS."""
    cfg = WorldConfig(grid=700)
    scenes = sample_scenes(cfg, 1, 1000, torch.Generator().manual_seed(0))
    planner = LearnedPlanner(crop_model(700), cfg)
    targets = {"expert": 0.5, "dg": 0.5, "d2coplan": 0.5}
    moving = dataclasses.replace(cfg, moving=True)
    episodes = sample_episodes(moving, 1, 1000, torch.Generator().manual_seed(0))
    mapper = dmp_mapper(moving)
    dmp_dg = MappedPlanner(mapper, DecentralizedGreedy(moving), moving)
    fns = {
        "expert": lambda: Expert(cfg)(scenes),
        "dg": lambda: DecentralizedGreedy(cfg)(scenes),
        "d2coplan": lambda: planner(scenes),
        "dmp + dg": lambda: dmp_dg(episodes),
    }
    for threads in (2, 1):
        torch.set_num_threads(threads)
        print(f"  {threads} thread(s), load average {os.getloadavg()[0]:.1f}:")
        for name, fn in fns.items():
            times = []
            for _ in range(3):
                t = time.perf_counter()
                fn()
                times.append(time.perf_counter() - t)
            best, goal = min(times), targets.get(name)
            calls = " ".join(f"{x:.3f}" for x in times)
            if goal is None:
                print(f"  {name:>9}: best {best:.3f} s of [{calls}] (no target)")
                continue
            verdict = "meets" if best <= goal else f"misses by {best - goal:.3f} s"
            print(f"  {name:>9}: best {best:.3f} s of [{calls}] (target <= {goal} s: {verdict})")
    peak = peak_rss_bytes() / 2**30
    verdict = "meets" if peak <= 4 else f"misses by {peak - 4:.2f} GiB"
    print(f"  whole evaluation peak RSS (VmHWM): {peak:.2f} GiB (target <= 4 GiB: {verdict})")


def peak_rss_bytes() -> int:
    """This process's peak RSS: ``VmHWM`` (reset by exec; ``ru_maxrss`` would carry the parent's
    peak over into a subprocess on Linux), else ``ru_maxrss``."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def plot(series: dict[str, dict[str, dict]], path: Path, note: str = "") -> None:
    """Log-log time and memory curves per stage, one column per series (dashed: baselines)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 8.5), layout="constrained")
    fig.suptitle(
        f"benchmarks/scale.py: one scene per call, dashed = the dense/sequential baseline of the "
        f"stage of the same colour{note}"
    )
    axes = fig.subplots(2, len(series), squeeze=False)
    palette = {stage: f"C{i}" for i, stage in enumerate((*STAGES, "graph"))}
    palette |= {base: palette[new] for new, base in BASELINES.items()}  # a baseline: its stage's
    for j, (title, res) in enumerate(series.items()):
        for stage, pts in res.items():
            if not pts:
                continue
            ns = sorted(pts)
            style = "--" if stage in BASELINES.values() else "-"
            kw = {"marker": "o", "label": stage, "color": palette.get(stage)}
            axes[0][j].loglog(ns, [pts[n][0] for n in ns], style, **kw)
            mem = [max(pts[n][1], 1) / 2**20 for n in ns]
            axes[1][j].loglog(ns, mem, style, **kw)
        axes[0][j].set_title(title)
        axes[0][j].set_ylabel("best wall time per call (s)")
        axes[1][j].set_ylabel("peak RSS growth (MiB)")
        axes[1][j].set_xlabel("robots N")
        for ax in axes[:, j]:
            ax.grid(True, which="both", alpha=0.3)
        axes[0][j].legend(fontsize=7, ncol=2)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    print(f"\nwrote {path}")


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--quick", action="store_true", help="small N only (under a minute)")
    ap.add_argument("--png", type=Path, default=None, help="default docs/figures/scale.png (full)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads for the series")
    ap.add_argument("--target-block", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    pinned = large_tensors_to_mmap()
    if args.target_block:
        target_block()
        return
    torch.set_num_threads(args.threads)
    t0 = time.perf_counter()
    load0 = os.getloadavg()
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} thread(s), "
        f"{os.cpu_count()} CPUs, load average {load0[0]:.1f} at start; "
        f"mmap threshold pinned: {pinned}"
    )
    scaled = QUICK_SCALED if args.quick else SCALED
    fixed = QUICK_FIXED if args.quick else FIXED
    series = {
        "scaled grids (paper densities)": run_series(
            "scaled grids, G = 100 sqrt(N/20)", [(n, scaled_grid(n)) for n in scaled], args.quick
        ),
        "fixed G = 100": run_series("fixed G = 100", [(n, 100) for n in fixed], args.quick),
    }
    if not args.quick:
        print("\n## target: N = 1000 on G = 700, best of 3 (fresh subprocess)")
        subprocess.run([sys.executable, __file__, "--target-block"], check=True)
    png = args.png or (None if args.quick else Path("docs/figures/scale.png"))
    load1 = os.getloadavg()
    if png is not None:
        note = (
            f"\n{torch.get_num_threads()} thread(s) on {os.cpu_count()} CPUs, load average "
            f"{load0[0]:.1f} -> {load1[0]:.1f} (shared machine: times inflated)"
        )
        plot(series, png, note)
    print(
        f"\ntotal {time.perf_counter() - t0:.0f} s; load average {load1[0]:.1f} at end "
        f"({os.cpu_count()} CPUs: above that, other jobs share the cores and times are inflated)"
    )


if __name__ == "__main__":
    main()

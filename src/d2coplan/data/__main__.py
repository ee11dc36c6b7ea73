"""``python -m d2coplan.data n_scenes=40000 n_robots=20``: generate (or reuse) a labelled dataset."""

from __future__ import annotations

import time
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from ..configs import config_dir, register_configs
from ..memory import check_generation
from ..world import WorldConfig
from .cache import check_cache_dir, check_sizes
from .dataset import load_or_generate

register_configs()


def _size(path: Path) -> str:
    n = path.stat().st_size
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{n} B"
        n /= 1024
    return f"{n} B"


@hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="generate")
def main(cfg: DictConfig) -> str:
    """Generate the dataset keyed by (world, n_scenes, n_robots, seed) and report where it lies."""
    # every value is checked (key, value and allowed range named) before any work
    sizes = {k: cfg[k] for k in ("n_scenes", "n_robots", "seed", "chunk")}
    check_sizes(**sizes)
    if cfg.cache_dir is None:
        raise ValueError("cache_dir=null: this command writes a dataset file; give it a folder")
    world = WorldConfig.from_dict(OmegaConf.to_container(cfg.world, resolve=True))
    check_generation(
        world, sizes["n_scenes"], sizes["n_robots"], sizes["chunk"]
    )  # before any folder
    check_cache_dir(cfg.cache_dir)
    t0 = time.perf_counter()
    ds, path, hit = load_or_generate(
        world, sizes["n_scenes"], sizes["n_robots"], sizes["seed"], cfg.cache_dir, sizes["chunk"]
    )
    dt = time.perf_counter() - t0
    if hit:
        print(
            f"reused cached dataset: {len(ds)} scenes x {ds.n_robots} robots ({dt:.2f} s to load)"
        )
    else:
        print(
            f"generated {len(ds)} scenes x {ds.n_robots} robots in {dt:.1f} s "
            f"({len(ds) / dt:.0f} scenes/s, generation + Expert labels)"
        )
    print(f"size on disk: {_size(path)}")
    print(f"path: {path}")
    return str(path)


if __name__ == "__main__":
    main()

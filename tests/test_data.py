"""Labelled datasets: reproducibility, caching, corruption handling, splits and PyG batches."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch

from d2coplan.data import generate, load_or_generate, pack_targets, scenes_to_batch, unpack_targets
from d2coplan.planners import Expert
from d2coplan.world import WorldConfig, local_maps, sample_scenes, shift_operator
from d2coplan.world.windows import windows_to_maps

CFG = WorldConfig(grid=40, sensing_range=3, step=8, comm_range=10.0)


def test_pack_roundtrip() -> None:
    t = torch.rand(5, 37, 37) < 0.2
    assert torch.equal(unpack_targets(pack_targets(t), 37), t)


def test_same_seed_same_bytes_and_labels_are_expert(tmp_path: Path) -> None:
    a, pa, hit_a = load_or_generate(
        CFG, 30, 6, seed=7, cache_dir=tmp_path / "a", chunk=8, progress=False
    )
    b, pb, hit_b = load_or_generate(
        CFG, 30, 6, seed=7, cache_dir=tmp_path / "b", chunk=8, progress=False
    )
    assert not hit_a and not hit_b
    assert pa.read_bytes() == pb.read_bytes()
    c, _, _ = load_or_generate(CFG, 30, 6, seed=8, cache_dir=None, chunk=8, progress=False)
    assert not torch.equal(a.targets, c.targets)
    s = a.scenes()
    assert torch.equal(a.actions(), Expert(CFG)(s))
    assert s.robots.shape == (30, 6, 2)


def test_cache_hit_on_second_run(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    a, p, hit = load_or_generate(CFG, 20, 4, seed=1, cache_dir=tmp_path, progress=False)
    mtime = p.stat().st_mtime_ns
    caplog.set_level("INFO")
    b, p2, hit2 = load_or_generate(CFG, 20, 4, seed=1, cache_dir=tmp_path, progress=False)
    assert hit2 and not hit and p2 == p and p.stat().st_mtime_ns == mtime
    assert "loaded cached dataset" in caplog.text
    assert torch.equal(a.targets, b.targets) and torch.equal(a.labels, b.labels)
    # another key (other world config) is another file
    _, p3, hit3 = load_or_generate(
        WorldConfig(grid=40, sensing_range=3, step=8, comm_range=11.0),
        20,
        4,
        seed=1,
        cache_dir=tmp_path,
        progress=False,
    )
    assert not hit3 and p3 != p


@pytest.mark.parametrize("damage", ["truncate", "flip", "garbage"])
def test_corrupted_cache_is_regenerated(tmp_path: Path, damage: str) -> None:
    a, p, _ = load_or_generate(CFG, 20, 4, seed=2, cache_dir=tmp_path, progress=False)
    raw = bytearray(p.read_bytes())
    if damage == "truncate":
        raw = raw[: len(raw) // 2]
    elif damage == "flip":
        # flip a byte inside the stored targets payload, keeping the archive readable
        blob = torch.load(p, weights_only=True)
        blob["tensors"]["targets"][0, 0] ^= 0xFF
        torch.save(blob, p)
        raw = bytearray(p.read_bytes())
    else:
        raw = bytearray(b"not a torch file")
    p.write_bytes(bytes(raw))
    b, p2, hit = load_or_generate(CFG, 20, 4, seed=2, cache_dir=tmp_path, progress=False)
    assert not hit
    assert torch.equal(a.targets, b.targets)
    assert load_or_generate(CFG, 20, 4, seed=2, cache_dir=tmp_path, progress=False)[2]


def test_no_temp_files_left(tmp_path: Path) -> None:
    load_or_generate(CFG, 10, 3, seed=0, cache_dir=tmp_path, progress=False)
    assert [f.name for f in tmp_path.iterdir() if f.name.endswith(".tmp")] == []


def test_splits_are_60_20_20_and_disjoint() -> None:
    ds, _, _ = load_or_generate(CFG, 50, 3, seed=0, progress=False)
    tr, va, te = ds.split("train"), ds.split("val"), ds.split("test")
    assert (len(tr), len(va), len(te)) == (30, 10, 10)
    allidx = torch.cat([tr, va, te])
    assert torch.equal(allidx.sort().values, torch.arange(50))
    assert torch.equal(ds.split("val"), va)
    with pytest.raises(ValueError, match="unknown split 'dev'"):
        ds.split("dev")


def test_batches_hold_local_maps_graph_and_labels() -> None:
    ds, _, _ = load_or_generate(CFG, 12, 5, seed=3, progress=False)
    idx = ds.split("train")
    batches = list(ds.batches(idx, batch_size=4))
    assert [b.num_graphs for b in batches] == [4, 3]
    b = batches[0]
    s = ds.scenes(idx[:4])
    # egocentric windows (23 = 2 (step + sensing_range) + 1) that hold exactly the local maps
    assert b.x is None and b.local_window.shape == (20, 1, 23, 23)
    full = windows_to_maps(CFG, b.local_window, b.pos.long())
    assert torch.equal(full[:, 0], local_maps(CFG, s).reshape(20, 40, 40))
    assert torch.equal(b.y, ds.actions(idx[:4]).reshape(20))
    assert torch.equal(b.batch, torch.arange(4).repeat_interleave(5))
    assert torch.equal(b.ptr, torch.tensor([0, 5, 10, 15, 20]))
    assert torch.equal(b.pos, s.robots.reshape(20, 2).float())
    dense = torch.zeros(20, 20)
    dense[b.edge_index[1], b.edge_index[0]] = b.edge_weight
    assert torch.allclose(dense, torch.block_diag(*shift_operator(CFG, s)))


def test_shuffled_batches_are_seeded() -> None:
    ds, _, _ = load_or_generate(CFG, 20, 3, seed=3, progress=False)
    idx = ds.split("train")

    def order(seed: int) -> list[int]:
        g = torch.Generator().manual_seed(seed)
        return torch.cat([b.y for b in ds.batches(idx, 4, shuffle=True, generator=g)]).tolist()

    assert order(0) == order(0) and order(0) != order(1)


def test_bad_sizes_raise() -> None:
    with pytest.raises(ValueError, match=r"n_robots=0 is out of range; allowed: >= 1"):
        load_or_generate(CFG, 10, 0)
    with pytest.raises(ValueError, match=r"n_scenes=0"):
        load_or_generate(CFG, 0, 3)


def test_scenes_to_batch_custom_maps() -> None:
    s = sample_scenes(CFG, 2, 3, torch.Generator().manual_seed(0))
    maps = torch.rand(2, 3, 4, 40, 40)
    b = scenes_to_batch(CFG, s, maps=maps)
    assert b.x.shape == (6, 4, 40, 40) and torch.equal(b.x[4], maps[1, 1])


def test_data_command_generates_then_reuses(tmp_path: Path) -> None:
    cmd = [
        sys.executable, "-m", "d2coplan.data", "n_scenes=30", "n_robots=4",
        f"cache_dir={tmp_path}", f"hydra.run.dir={tmp_path / 'run'}",
        "world.grid=40", "world.sensing_range=3", "world.step=8",
    ]  # fmt: skip
    first = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert first.returncode == 0, first.stderr
    assert "scenes/s" in first.stdout and "generated" in first.stdout
    second = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert second.returncode == 0, second.stderr
    assert "reused cached dataset" in second.stdout
    assert len(list(tmp_path.glob("scenes-*.pt"))) == 1


def test_threads_do_not_change_the_dataset() -> None:
    one = generate(CFG, 25, 5, seed=4, chunk=6, progress=False, workers=1)
    two = generate(CFG, 25, 5, seed=4, chunk=6, progress=False, workers=2)
    for a, b in ((one.targets, two.targets), (one.robots, two.robots), (one.labels, two.labels)):
        assert torch.equal(a, b)

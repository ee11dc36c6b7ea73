"""Moving targets: reflection, velocities, episode histories and the moving-target dataset."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from d2coplan.data.moving import load_or_generate_moving
from d2coplan.planners import Expert
from d2coplan.world import WorldConfig, local_map_masks, local_maps, sample_scenes
from d2coplan.world.motion import (
    move_targets,
    reflect,
    sample_episodes,
    sample_velocities,
    target_counts,
    target_occupancy,
    target_positions,
)

CFG = WorldConfig(grid=40, sensing_range=3, step=8, comm_range=10.0, moving=True)


def _brute_force_step(p: int, v: int, g: int) -> tuple[int, int]:
    """One step of one coordinate, bounced off the wall cell by cell."""
    for _ in range(abs(v)):
        s = 1 if v > 0 else -1
        if not 0 <= p + s <= g - 1:
            v = -v
            s = -s
        p += s
    return p, v


def test_reflection_matches_a_per_target_loop() -> None:
    g = 7
    gen = torch.Generator().manual_seed(3)
    pos = torch.randint(0, g, (3, 11, 2), generator=gen)
    vel = torch.randint(-5, 6, (3, 11, 2), generator=gen)  # up to |v| = G - 2: several bounces
    steps = torch.arange(9)
    got = move_targets(WorldConfig(grid=g, sensing_range=0, step=2), pos, vel, steps)
    for b in range(3):
        for t in range(11):
            for ax in range(2):
                p, v = int(pos[b, t, ax]), int(vel[b, t, ax])
                for k in steps.tolist():
                    assert got[b, k, t, ax] == p, (b, t, ax, k)
                    p, v = _brute_force_step(p, v, g)


def test_reflect_rule_examples() -> None:
    # past G-1 by d lands on G-1-d; past 0 by d lands on d
    assert reflect(torch.tensor([10, 11, 12, -1, -2, 18, 19]), 10).tolist() == [8, 7, 6, 1, 2, 0, 1]


def test_velocities_in_range_shared_and_per_target() -> None:
    g = torch.Generator().manual_seed(0)
    per = sample_velocities(CFG, 64, 50, g)
    assert per.shape == (64, 50, 2) and per.dtype == torch.long
    assert per.min() == -CFG.max_speed and per.max() == CFG.max_speed
    assert (per != per[:, :1]).any(dim=1).all()  # targets of a scene differ
    shared = sample_velocities(WorldConfig(**{**CFG.to_dict(), "shared_velocity": True}), 64, 50, g)
    assert shared.shape == (64, 50, 2)
    assert (shared == shared[:, :1]).all()
    assert (shared[:, 0] != shared[:1, 0]).any()  # but scenes differ


def test_target_positions_and_counts_roundtrip() -> None:
    scenes = sample_scenes(CFG, 5, 3, torch.Generator().manual_seed(1))
    pos, valid = target_positions(scenes.targets)
    assert valid.sum(1).tolist() == scenes.targets.flatten(1).sum(1).tolist()
    assert torch.equal(target_occupancy(CFG.grid, pos, valid), scenes.targets)
    # two targets on one cell: counts say 2, occupancy says 1
    p = torch.tensor([[[1, 1], [1, 1], [2, 3]]])
    c = target_counts(4, p, torch.tensor([[True, True, False]]))
    assert (
        c[0, 1, 1] == 2
        and c.sum() == 2
        and target_occupancy(4, p, torch.ones(1, 3).bool()).sum() == 2
    )


def test_episode_history_shapes_contents_and_next_step() -> None:
    gen = torch.Generator().manual_seed(5)
    ep = sample_episodes(CFG, 4, 6, gen)
    h = CFG.history
    assert ep.counts.shape == (4, h + 1, 40, 40) and ep.counts.dtype == torch.uint8
    assert torch.equal(ep.occupancy, ep.counts > 0)
    hist = ep.history(CFG)
    assert hist.shape == (4, 6, h, 40, 40) and hist.dtype == torch.float32
    win = local_map_masks(CFG, ep.robots)
    for t in range(h):
        # channel t = the robot's own window of the counts at step t, nothing outside it
        assert torch.equal(hist[:, :, t], (win * ep.counts[:, None, t]).float())
    assert not hist.bool()[~win[:, :, None].expand_as(hist)].any()
    assert hist.max() > 1  # some observed cell holds several targets
    nxt = ep.next_scenes
    assert torch.equal(nxt.targets, ep.counts[:, h]) and torch.equal(nxt.robots, ep.robots)
    # targets actually move; occupied cells never grow and no target is lost
    assert not torch.equal(ep.occupancy[:, 0], ep.occupancy[:, h])
    occupied = ep.occupancy.flatten(2).sum(-1)
    assert (occupied[:, 1:] <= occupied[:, :1]).all()
    total = ep.counts.flatten(2).sum(-1)
    assert (total == total[:, :1]).all()


def test_episode_is_the_scene_moved_with_its_velocities() -> None:
    ep = sample_episodes(CFG, 3, 5, torch.Generator().manual_seed(9))
    gen = torch.Generator().manual_seed(9)
    scenes = sample_scenes(CFG, 3, 5, gen)
    pos, valid = target_positions(scenes.targets)
    vel = sample_velocities(CFG, 3, pos.shape[1], gen)
    assert torch.equal(ep.occupancy[:, 0], scenes.targets)
    for b in range(3):
        want = torch.zeros(CFG.grid, CFG.grid, dtype=torch.uint8)
        for t in range(int(valid[b].sum())):
            r, c = int(pos[b, t, 0]), int(pos[b, t, 1])
            vr, vc = int(vel[b, t, 0]), int(vel[b, t, 1])
            for _ in range(CFG.history):
                r, vr = _brute_force_step(r, vr, CFG.grid)
                c, vc = _brute_force_step(c, vc, CFG.grid)
            want[r, c] += 1
        assert torch.equal(ep.counts[b, -1], want)


def test_episodes_reproducible() -> None:
    a = sample_episodes(CFG, 3, 4, torch.Generator().manual_seed(2))
    b = sample_episodes(CFG, 3, 4, torch.Generator().manual_seed(2))
    c = sample_episodes(CFG, 3, 4, torch.Generator().manual_seed(3))
    assert torch.equal(a.counts, b.counts) and torch.equal(a.robots, b.robots)
    assert not torch.equal(a.counts, c.counts)


def test_moving_dataset_cache_labels_and_batches(tmp_path: Path, caplog) -> None:
    ds, path, hit = load_or_generate_moving(
        CFG, 10, 4, seed=1, cache_dir=tmp_path, chunk=4, progress=False
    )
    assert not hit and path.is_file()
    assert ds.counts.dtype == torch.uint8 and ds.counts.shape == (10, CFG.history + 1, 40, 40)
    ep = ds.episodes()
    assert torch.equal(ds.actions(), Expert(CFG)(ep.next_scenes))  # labels on the next-step truth
    ds2, _, hit2 = load_or_generate_moving(
        CFG, 10, 4, seed=1, cache_dir=tmp_path, chunk=4, progress=False
    )
    assert hit2 and torch.equal(ds2.counts, ds.counts)
    # corrupt one byte of the payload: detected and regenerated
    blob = torch.load(path, weights_only=True)
    labels = blob["tensors"]["labels"]
    labels[0, 0] = (int(labels[0, 0]) + 1) % 5
    torch.save(blob, path)
    caplog.set_level("WARNING")
    ds3, _, hit3 = load_or_generate_moving(
        CFG, 10, 4, seed=1, cache_dir=tmp_path, chunk=4, progress=False
    )
    assert not hit3 and "corrupted" in caplog.text and torch.equal(ds3.labels, ds.labels)
    b = next(ds.batches(torch.arange(3), batch_size=3))
    n = 3 * 4
    assert b.x.shape == (n, CFG.history, 40, 40) and b.target_map.shape == (n, 1, 40, 40)
    truth = local_maps(CFG, ep[:3].next_scenes).reshape(n, 1, 40, 40)  # counts
    assert torch.equal(b.truth_map, truth) and torch.equal(b.target_map, (truth > 0).float())
    assert b.truth_map.max() > 1  # the planner's truth counts, the DMP's target is occupancy
    assert torch.equal(b.y, ds.actions(torch.arange(3)).reshape(-1))
    assert b.window.dtype == torch.bool and not b.x.bool()[~b.window.expand_as(b.x)].any()


@pytest.mark.parametrize("shared", [False, True])
def test_shared_velocity_moves_the_whole_map(shared: bool) -> None:
    # with one shared velocity and no border contact, step t is step 0 shifted by t * v
    cfg = WorldConfig(**{**CFG.to_dict(), "shared_velocity": shared})
    ep = sample_episodes(cfg, 16, 2, torch.Generator().manual_seed(4))
    inner = slice(8, 32)
    shifted = []
    for b in range(16):
        o0, o1 = ep.occupancy[b, 0], ep.occupancy[b, 1]
        hits = [
            torch.equal(torch.roll(o0, (dr, dc), (0, 1))[inner, inner], o1[inner, inner])
            for dr in range(-2, 3)
            for dc in range(-2, 3)
        ]
        shifted.append(any(hits))
    assert all(shifted) if shared else not any(shifted)

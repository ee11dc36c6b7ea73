"""Fresh labelled scenes every epoch: reproducible from the shuffle generator, new each epoch,
never the cached validation and test scenes, and labelled by the Expert."""

from __future__ import annotations

from types import SimpleNamespace

import torch

from d2coplan.data import generate
from d2coplan.pipeline import fresh_batches
from d2coplan.planners import Expert
from d2coplan.world import WorldConfig

WORLD = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=12.0)
DATA = SimpleNamespace(fresh_per_epoch=12, chunk=5, n_robots=4, seed=0)


def _epoch(source, g):
    batches = list(source(g))
    return torch.cat([b.local_window for b in batches]), torch.cat([b.y for b in batches])


def test_fresh_epochs_replay_exactly_from_the_generator_and_differ_between_epochs() -> None:
    source = fresh_batches(WORLD, DATA, batch_size=5)
    g = torch.Generator().manual_seed(3)
    first = _epoch(source, g)
    state = g.get_state()
    second = _epoch(source, g)
    assert not torch.equal(first[0], second[0])  # a new draw of scenes every epoch
    g2 = torch.Generator()
    g2.set_state(state)  # a resumed run restores the generator: the same epoch again
    again = _epoch(source, g2)
    assert torch.equal(again[0], second[0]) and torch.equal(again[1], second[1])


def test_fresh_scenes_are_expert_labelled_and_never_the_cached_scenes() -> None:
    cached = generate(WORLD, 40, 4, seed=0, chunk=5, progress=False)  # same seed and chunk
    source = fresh_batches(WORLD, DATA, batch_size=12)
    g = torch.Generator().manual_seed(0)
    for _ in range(3):
        (batch,) = list(source(g))
        n = batch.num_graphs
        pos = batch.pos.long().view(n, 4, 2)
        # the labels are the Expert's on those scenes
        from d2coplan.world import Scenes
        from d2coplan.world.windows import windows_to_maps

        maps = windows_to_maps(WORLD, batch.local_window.view(n, 4, 1, 23, 23), pos)[:, :, 0]
        targets = maps.bool().any(1)  # the union of the windows holds every footprint's targets
        labels = Expert(WORLD)(Scenes(targets=targets, robots=pos, batch_size=[n]))
        assert torch.equal(labels.view(-1), batch.y)
        robots = cached.robots.long()
        same = (pos[:, None] == robots[None]).flatten(2).all(2)  # [fresh, cached]
        assert not same.any()


def test_ranks_label_disjoint_parts_of_one_epoch_and_one_rank_is_unchanged() -> None:
    """DDP: each of 2 ranks labels fresh_per_epoch // 2 scenes, disjoint from the other's; with
    one rank the epoch is the block of the seed stream the generator picks, as before."""
    g = torch.Generator().manual_seed(5)
    parts = [_epoch(fresh_batches(WORLD, DATA, 3, rank=r, world_size=2), _copy(g)) for r in (0, 1)]
    assert [len(p[1]) for p in parts] == [6 * 4, 6 * 4]  # 12 // 2 scenes x 4 robots each
    a, b = (p[0].flatten(1) for p in parts)
    assert not (a[:, None] == b[None]).all(-1).any()  # no robot's window of one rank in the other
    # one rank: the epoch as labelled before ranks existed (block of ceil(12 / 5) = 3 chunks)
    ref = _copy(g)
    block = int(torch.randint(0, 1 << 16, (1,), generator=ref))
    ds = generate(WORLD, 12, 4, seed=0, chunk=5, progress=False, purpose="fresh_data",
                  first_chunk=block * 3)  # fmt: skip
    want = list(ds.batches(torch.arange(12), 5, shuffle=True, generator=ref))
    got = list(fresh_batches(WORLD, DATA, 5)(_copy(g)))
    assert len(got) == len(want) == 3
    for x, y in zip(got, want, strict=True):
        assert torch.equal(x.local_window, y.local_window) and torch.equal(x.y, y.y)


def _copy(g: torch.Generator) -> torch.Generator:
    """A generator in ``g``'s state (``g`` itself is left as it is)."""
    out = torch.Generator()
    out.set_state(g.get_state())
    return out


def test_team_sizes_give_each_size_an_equal_share_of_expert_labelled_robots() -> None:
    from d2coplan.world import Scenes
    from d2coplan.world.windows import windows_to_maps

    data = SimpleNamespace(**{**vars(DATA), "fresh_per_epoch": 24}, team_sizes=[2, 4, 8])
    g = torch.Generator().manual_seed(9)
    batches = list(fresh_batches(WORLD, data, 4)(g))
    robots = {}
    for b in batches:
        n = b.num_graphs
        k = b.pos.shape[0] // n
        # scenes per batch keep the robots per batch
        assert b.num_graphs == max(1, round(4 * 4 / k))
        pos = b.pos.long().view(n, k, 2)
        maps = windows_to_maps(WORLD, b.local_window.view(n, k, 1, 23, 23), pos)[:, :, 0]
        labels = Expert(WORLD)(Scenes(targets=maps.bool().any(1), robots=pos, batch_size=[n]))
        assert torch.equal(labels.view(-1), b.y)
        robots[k] = robots.get(k, 0) + n * k
    # 24 scenes of 4 robots = 96 robot-samples, a third for each size: 16, 8 and 4 scenes
    assert robots == {2: 32, 4: 32, 8: 32}
    sizes = [b.pos.shape[0] // b.num_graphs for b in batches]
    assert sizes != sorted(sizes)  # the sizes are interleaved, not one after the other
    again = list(fresh_batches(WORLD, data, 4)(torch.Generator().manual_seed(9)))
    assert all(torch.equal(a.pos, b.pos) for a, b in zip(batches, again, strict=True))

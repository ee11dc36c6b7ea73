"""The DMP -> D2CoPlan chain under covered_once (issue 21): it reads only the targets still to cover.

The chain used to read histories holding covered targets and to mask only the cells covered
targets held at ``t`` (they move), while the DMP gives an empty history a background probability
on every cell; the planner then chased the team's own covered targets. These tests script
episodes and compare the chain's input with a hand-built reference in the robot's frame.
"""

from __future__ import annotations

import dataclasses

import pytest
import torch
from torch import nn

from d2coplan.envs import CoverageEnv
from d2coplan.envs.observations import window_history
from d2coplan.nn.dmp import DMP
from d2coplan.rl.actor import GreedyPolicy, imitation_net
from d2coplan.world.windows import window_half
from rl_helpers import WORLD, tiny_model

MOVING = dataclasses.replace(WORLD, moving=True)
H, S, V = MOVING.history, MOVING.sensing_range, MOVING.max_speed
HALF, G = window_half(MOVING), MOVING.grid
W = 2 * HALF + 1


def tiny_dmp(seed: int = 0) -> DMP:
    """A cropped DMP with spread-out weights (its empty-history output is nowhere zero)."""
    torch.manual_seed(seed)
    dmp = DMP(in_channels=H, window=HALF)
    for p in dmp.parameters():
        nn.init.normal_(p, std=0.4)
    return dmp.eval()


class Spy(nn.Module):
    """Records the planner's input channel 0 (the chain's map) ``[n, W, W]`` at every call."""

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.inner, self.seen = model, []
        self.in_channels = model.in_channels

    def forward(self, batch):
        self.seen.append(batch.local_window[:, 0].clone())
        return self.inner(batch)


def chain(dmp: DMP, reach: bool = True) -> tuple[GreedyPolicy, Spy]:
    net = imitation_net(tiny_model(), MOVING, True, dmp=dmp, reach=reach)
    net.model = spy = Spy(net.model)
    return GreedyPolicy(net, True), spy


def scripted(robot: tuple[int, int], targets: list[tuple[tuple[int, int], tuple[int, int]]]):
    """One env, one robot at ``robot``, targets ``(cell at t = 0, velocity)`` (no reflection)."""
    env = CoverageEnv(num_envs=1, n_robots=1, world=MOVING, max_steps=4, covered_once=True)
    env.reset()
    s = env._state
    s["valid"][:], s["vel"][:], s["pos0"][:] = False, 0, 0
    for k, (p, v) in enumerate(targets):
        s["vel"][0, k] = torch.tensor(v)
        s["pos0"][0, k] = torch.tensor(p) - (H - 1) * s["vel"][0, k]
        s["valid"][0, k] = True
    s["robots"][:] = torch.tensor(robot)
    s["pos_hist"][:] = torch.tensor(robot)
    s["occ_hist"] = torch.stack(
        [env._counts_at(s, torch.full_like(s["tau"], k)) for k in range(H)], 1
    )
    s["targets"] = s["occ_hist"][:, -1]
    return env, env._done(env._observe())


def in_plus(cell, centre) -> bool:
    dr, dc = abs(cell[0] - centre[0]), abs(cell[1] - centre[1])
    return (dr <= HALF and dc <= S) or (dr <= S and dc <= HALF)


def reference_input(dmp, targets, robots, covered, t) -> torch.Tensor:
    """The chain's map by hand at step ``t``: the uncovered targets' history windows in the frame of
    the robot's cell ``robots[t]`` (channel k: step ``t - H + 1 + k``, inside that step's plus),
    the DMP on them, kept within V of an uncovered target of the window at ``t``: ``[W, W]``."""
    hist = torch.zeros(H, W, W)
    here = robots[t]
    for k in range(H):
        step = t - H + 1 + k
        centre = robots[max(step, 0)]  # the robot stood still during the warm-up
        for j, (p, v) in enumerate(targets):
            if j in covered:
                continue
            cell = (p[0] + v[0] * step, p[1] + v[1] * step)
            u, w = cell[0] - here[0] + HALF, cell[1] - here[1] + HALF
            if 0 <= u < W and 0 <= w < W and in_plus(cell, centre):
                hist[k, u, w] += 1
    pos = torch.tensor([here])
    p = dmp.occupancy_window(hist[None], pos, G, _plus())[0, 0]
    keep = torch.zeros(W, W, dtype=torch.bool)
    for u, w in (hist[-1] > 0).nonzero().tolist():
        keep[max(u - V, 0) : u + V + 1, max(w - V, 0) : w + V + 1] = True
    return p * keep


def _plus() -> torch.Tensor:
    d = torch.arange(-HALF, HALF + 1).abs()
    return ((d[:, None] <= HALF) & (d[None, :] <= S)) | ((d[:, None] <= S) & (d[None, :] <= HALF))


def test_chain_never_gains_from_covered_targets_in_a_scripted_episode(one_thread):
    """Robot at (20, 20); A at (20, 21) moving right, B at (20, 12) standing. Step 0: stay, which
    covers A; step 1: A (covered) is at (20, 23) next, B is uncovered; the robot moves left onto
    B, covering it; step 2: nothing uncovered is left in view. At every step the chain's input is
    the DMP on the uncovered targets' history with its reach mask, by hand in the robot's frame;
    it is zero on the cell a covered target holds at t + 1 and zero everywhere once all are
    covered (the old chain kept the DMP's guess of where A goes, and a nonzero background)."""
    dmp = tiny_dmp()
    targets = [((20, 21), (0, 1)), ((20, 12), (0, 0))]
    env, td = scripted((20, 20), targets)
    policy, spy = chain(dmp)
    robots, covered, actions = [(20, 20), (20, 20), (20, 12)], [set(), {0}, {0, 1}], [0, 3, 0]
    for t, a in enumerate(actions):
        policy(td.clone())
        got = spy.seen[-1][0]
        want = reference_input(dmp, targets, robots, covered[t], t)
        torch.testing.assert_close(got, want, atol=1e-6, rtol=1e-6)
        cov = td["agents", "covered_window"][0, 0]  # the env's: covered targets' cells at t
        want_cov = torch.zeros(W, W, dtype=cov.dtype)
        for j in covered[t]:
            (r, c), (vr, vc) = targets[j]
            want_cov[r + vr * t - robots[t][0] + HALF, c + vc * t - robots[t][1] + HALF] += 1
        assert torch.equal(cov, want_cov)
        if t == 1:
            assert float(got[HALF, 23 - 20 + HALF]) == 0.0  # A's cell at t + 1
            assert float(got[HALF, 12 - 20 + HALF]) > 0.0  # B: still to cover
        if t == 2:
            assert not got.any()  # all covered: nothing to gain anywhere
        td = env.step(td.set(("agents", "action"), torch.tensor([[a]])))["next"]
    assert env._state["covered"][0, :2].all()


def _delete_covered(env: CoverageEnv) -> torch.Tensor:
    """The history windows of the same episode with every covered target deleted from the world."""
    s = env._state
    keep = s["valid"] & ~s["covered"]
    taus = [s["tau"] - (H - 1 - k) for k in range(H)]
    occ = torch.stack([env._counts(env._positions_at(s, tau), keep) for tau in taus], 1)
    return window_history(env, occ)


@pytest.mark.parametrize("seed", [0, 3])
def test_chain_input_is_blind_to_covered_targets(seed, one_thread):
    """Over random covered_once rollouts the chain's input equals its input on the same episode
    with the covered targets deleted (an uncovered history and nothing covered)."""
    dmp = tiny_dmp(seed)
    env = CoverageEnv(
        num_envs=3, n_robots=4, world=MOVING, max_steps=6, covered_once=True, seed=seed
    )
    policy, spy = chain(dmp)
    td = env.reset()
    gen = torch.Generator().manual_seed(seed)
    n_covered = 0
    for _ in range(5):
        policy(td.clone())
        got = spy.seen[-1]
        clean = td.clone()
        clean["agents", "window_history"] = _delete_covered(env)
        clean["agents", "covered_history"] = torch.zeros_like(td["agents", "covered_history"])
        policy(clean)
        assert torch.equal(got, spy.seen[-1])
        n_covered += int(td["agents", "covered_history"].sum())
        acts = torch.randint(0, 5, (3, 4), generator=gen)
        td = env.step(td.set(("agents", "action"), acts))["next"]
    assert n_covered > 0  # covered targets were in view, so the property was exercised


def test_covered_history_is_the_covered_targets_in_the_window_history():
    """The env's covered history: its last channel is the covered window, it never exceeds the
    window history, and the history minus it is the history with the covered targets deleted."""
    env = CoverageEnv(num_envs=3, n_robots=4, world=MOVING, max_steps=6, covered_once=True, seed=5)
    td = env.reset()
    gen = torch.Generator().manual_seed(5)
    for _ in range(5):
        ch, wh = td["agents", "covered_history"], td["agents", "window_history"]
        assert torch.equal(ch[:, :, -1], td["agents", "covered_window"])
        assert (ch <= wh).all()
        assert torch.equal((wh - ch), _delete_covered(env))
        acts = torch.randint(0, 5, (3, 4), generator=gen)
        td = env.step(td.set(("agents", "action"), acts))["next"]
    assert td["agents", "covered_history"][:, :, :-1].any()  # older channels hold covered ones

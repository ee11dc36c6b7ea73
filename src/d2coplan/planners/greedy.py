"""Batched greedy assignment with incremental box sums (the engine behind Expert and DG).

Each greedy problem holds candidate boxes ``[N, A, 4]`` over one target map. Initial candidate values
come from one summed-area table; after each pick only the newly covered targets (those inside the
picked box, at most ``footprint_size``^2 cells) are summed again, in a small local table, and
subtracted from every candidate that intersects the picked box. That is O(N * (W^2 + N * A)) per
problem instead of the O(N^2 * A * G^2) of re-summing masks, and runs over all problems at once.
"""

from __future__ import annotations

import torch


def summed_area(x: torch.Tensor) -> torch.Tensor:
    """Zero-padded summed-area table of ``[P, H, W]``: int32 ``[P, H+1, W+1]``."""
    p, h, w = x.shape
    s = torch.zeros(p, h + 1, w + 1, dtype=torch.int32, device=x.device)
    s[:, 1:, 1:] = x.to(torch.int32).cumsum(1).cumsum(2)
    return s


def box_sums(sat: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
    """Sum inside inclusive boxes ``[P, M, 4]`` from a summed-area table ``[P, H+1, W+1]``: ``[P, M]``."""
    p, m = boxes.shape[:2]
    w1 = sat.shape[-1]
    flat = sat.reshape(p, -1)
    r0, r1, c0, c1 = boxes.unbind(-1)

    def at(r: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        return flat.gather(1, r * w1 + c)

    return at(r1 + 1, c1 + 1) - at(r0, c1 + 1) - at(r1 + 1, c0) + at(r0, c0)


def greedy_assign(
    targets: torch.Tensor,
    boxes: torch.Tensor,
    active: torch.Tensor | None = None,
    ego: torch.Tensor | None = None,
    window: int | None = None,
) -> torch.Tensor:
    """Greedy max-coverage assignment of one box per active robot, batched over P problems.

    Args:
        targets: bool ``[P, G, G]`` target occupancy of each problem.
        boxes: long ``[P, N, A, 4]`` inclusive candidate boxes ``(r0, r1, c0, c1)`` on the grid.
        active: bool ``[P, N]`` robots that take part (default all); others keep action 0.
        ego: long ``[P]``: stop a problem as soon as this robot is assigned (DG); default none.
        window: largest box side (default: inferred from ``boxes``).

    Returns:
        long ``[P, N]``: each robot's action. Picks the (robot, action) with the most uncovered
        targets; ties go to the lowest robot index, then the lowest action index.
    """
    p, n, a = boxes.shape[:3]
    g = targets.shape[-1]
    dev = boxes.device
    actions = torch.zeros(p, n, dtype=torch.long, device=dev)
    if p == 0 or n == 0:
        return actions
    if active is None:
        active = torch.ones(p, n, dtype=torch.bool, device=dev)
    if window is None:
        window = int(
            torch.maximum(boxes[..., 1] - boxes[..., 0], boxes[..., 3] - boxes[..., 2]).max() + 1
        )
    w = window
    flat_boxes = boxes.reshape(p, n * a, 4)
    values = box_sums(summed_area(targets), flat_boxes).view(p, n, a)
    values = values.masked_fill(~active[..., None], -1)
    # uncovered targets, padded so that a w x w window anchored at any box corner stays inside
    uncovered = torch.zeros(p, g + w, g + w, dtype=torch.bool, device=dev)
    uncovered[:, :g, :g] = targets
    ar = torch.arange(w, device=dev)
    live = torch.arange(p, device=dev)  # problems still assigning, as indices into the outputs
    remaining = active.sum(1)
    for _ in range(n):
        if live.numel() == 0:
            break
        best_val, best = values.view(live.numel(), n * a).max(1)
        # torch.max returns the first maximal index, i.e. lowest robot, then lowest action
        robot, action = best // a, best % a
        # every remaining value is 0 (or none left): remaining robots would all take action 0
        zero = best_val <= 0
        li = torch.arange(live.numel(), device=dev)
        actions[live, robot] = torch.where(zero, 0, action)
        done = zero.clone()
        values[li, robot] = -1
        remaining = remaining - 1
        done |= remaining <= 0
        if ego is not None:
            done |= robot == ego
        picked = flat_boxes[li, best]  # [L, 4]
        r0, r1, c0, c1 = picked.unbind(-1)
        rows = r0[:, None] + ar
        cols = c0[:, None] + ar
        inbox = (ar[None, :] <= (r1 - r0)[:, None])[:, :, None] & (
            ar[None, :] <= (c1 - c0)[:, None]
        )[:, None, :]
        idx = (li[:, None, None], rows[:, :, None], cols[:, None, :])
        win = uncovered[idx]
        newly = win & inbox
        uncovered[idx] = win & ~inbox
        # subtract the newly covered targets inside each candidate's intersection with the pick
        local = summed_area(newly)
        q = flat_boxes
        ir0 = torch.maximum(q[..., 0], r0[:, None]) - r0[:, None]
        ir1 = torch.minimum(q[..., 1], r1[:, None]) - r0[:, None]
        ic0 = torch.maximum(q[..., 2], c0[:, None]) - c0[:, None]
        ic1 = torch.minimum(q[..., 3], c1[:, None]) - c0[:, None]
        hit = (ir0 <= ir1) & (ic0 <= ic1)
        inter = torch.stack(
            [ir0.clamp(0, w - 1), ir1.clamp(0, w - 1), ic0.clamp(0, w - 1), ic1.clamp(0, w - 1)],
            dim=-1,
        )
        dec = box_sums(local, inter) * hit
        v = values.view(live.numel(), n * a)
        values = torch.where(v >= 0, v - dec, v).view(live.numel(), n, a)
        keep = ~done
        if not bool(keep.all()):
            live, values, uncovered = live[keep], values[keep], uncovered[keep]
            flat_boxes, remaining = flat_boxes[keep], remaining[keep]
            if ego is not None:
                ego = ego[keep]
    return actions

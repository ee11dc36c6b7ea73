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
    """Zero-padded summed-area table of ``[P, H, W]``: float32 ``[P, H+1, W+1]``.

    float32 holds every count exactly up to 2^24 cells, and its cumsum is several times faster
    than an integer one on the CPU.
    """
    return torch.nn.functional.pad(x.float().cumsum(2).cumsum(1), (1, 0, 1, 0))


def box_sums(sat: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
    """Sum inside inclusive boxes ``[P, M, 4]`` from a summed-area table ``[P, H+1, W+1]``: ``[P, M]``."""
    p, m = boxes.shape[:2]
    w1 = sat.shape[-1]
    flat = sat.reshape(p, -1)
    r0, r1, c0, c1 = boxes.unbind(-1)

    def at(r: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        return flat.gather(1, r * w1 + c)

    return at(r1 + 1, c1 + 1) - at(r0, c1 + 1) - at(r1 + 1, c0) + at(r0, c0)


def initial_values(targets: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
    """Targets inside each candidate box: float ``[P, N, A]`` from targets ``[P, G, G]``, boxes ``[P, N, A, 4]``."""
    p, n, a = boxes.shape[:3]
    return box_sums(summed_area(targets), boxes.reshape(p, n * a, 4)).view(p, n, a)


def greedy_assign(
    targets: torch.Tensor,
    boxes: torch.Tensor,
    active: torch.Tensor | None = None,
    ego: torch.Tensor | None = None,
    window: int | None = None,
    values: torch.Tensor | None = None,
) -> torch.Tensor:
    """Greedy max-coverage assignment of one box per active robot, batched over P problems.

    Args:
        targets: bool ``[P, G, G]`` target occupancy of each problem.
        boxes: long ``[P, N, A, 4]`` inclusive candidate boxes ``(r0, r1, c0, c1)`` on the grid.
        active: bool ``[P, N]`` robots that take part (default all); others keep action 0.
        ego: long ``[P]``: stop a problem as soon as this robot is assigned (DG); default none.
        window: largest box side (default: inferred from ``boxes``).
        values: float ``[P, N, A]`` targets inside each box, when already known (DG shares one
            table per scene across its sub-problems); computed from ``targets`` otherwise.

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
    if values is None:
        values = initial_values(targets, boxes)
    values = values.masked_fill(~active[..., None], -1.0)
    if g < w:
        raise ValueError(f"grid {g} is smaller than the box window {w}")
    # uncovered targets, flattened so that each pick reads and clears a w x w window with one
    # gather and one scatter; windows are anchored inside the grid (grid >= w is validated)
    uncovered = targets.reshape(p, g * g).clone()
    ar = torch.arange(w, device=dev)
    win_offsets = (ar[:, None] * g + ar[None, :]).reshape(-1)  # [w*w]
    live = torch.arange(p, device=dev)  # problems still in the working set, as output indices
    finished = torch.zeros(p, dtype=torch.bool, device=dev)  # done, awaiting removal
    remaining = active.sum(1)
    for _ in range(n):
        m = live.numel()
        if m == 0:
            break
        best_val, best = values.view(m, n * a).max(1)
        # torch.max returns the first maximal index, i.e. lowest robot, then lowest action
        robot, action = best // a, best % a
        # every remaining value is 0 (or none left): remaining robots would all take action 0
        zero = best_val <= 0
        li = torch.arange(m, device=dev)
        rows = live[~finished]
        actions[rows, robot[~finished]] = torch.where(zero, 0, action)[~finished]
        values[li, robot] = -1
        remaining = remaining - 1
        done = zero | (remaining <= 0)
        if ego is not None:
            done |= robot == ego
        picked = flat_boxes[li, best]  # [L, 4]
        r0, r1, c0, c1 = picked.unbind(-1)
        a0, b0 = r0.clamp(max=g - w), c0.clamp(max=g - w)  # window anchor
        flat_idx = (a0 * g + b0)[:, None] + win_offsets  # [L, w*w]
        wr, wc = ar[None, :] + a0[:, None], ar[None, :] + b0[:, None]  # window rows / cols
        inbox = ((wr >= r0[:, None]) & (wr <= r1[:, None]))[:, :, None] & (
            (wc >= c0[:, None]) & (wc <= c1[:, None])
        )[:, None, :]
        inbox = inbox.view(m, w * w)
        win = uncovered.gather(1, flat_idx)
        newly = win & inbox
        uncovered.scatter_(1, flat_idx, win & ~inbox)
        # subtract the newly covered targets inside each candidate's intersection with the pick
        local = summed_area(newly.view(m, w, w))
        q = flat_boxes
        ir0 = torch.maximum(q[..., 0], r0[:, None]) - a0[:, None]
        ir1 = torch.minimum(q[..., 1], r1[:, None]) - a0[:, None]
        ic0 = torch.maximum(q[..., 2], c0[:, None]) - b0[:, None]
        ic1 = torch.minimum(q[..., 3], c1[:, None]) - b0[:, None]
        hit = (ir0 <= ir1) & (ic0 <= ic1)
        inter = torch.stack([ir0, ir1, ic0, ic1], dim=-1).clamp_(0, w - 1)
        dec = box_sums(local, inter) * hit
        v = values.view(m, n * a)
        finished |= done
        # finished problems keep running on dummy values until removed; they write nothing
        values = torch.where((v >= 0) & ~finished[:, None], v - dec, -1.0).view(m, n, a)
        # drop finished problems once they are a quarter of the working set (copies cost too)
        n_fin = int(finished.sum())
        if n_fin and 4 * n_fin >= m:
            keep = ~finished
            live, values, uncovered = live[keep], values[keep], uncovered[keep]
            flat_boxes, remaining, finished = flat_boxes[keep], remaining[keep], finished[keep]
            if ego is not None:
                ego = ego[keep]
    return actions

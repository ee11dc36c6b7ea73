"""Batched greedy assignment with incremental box sums (the engine behind Expert and DG).

Each greedy problem holds candidate boxes ``[N, A, 4]`` over one target map. Initial candidate values
come from one summed-area table; after each pick only the newly covered targets (those inside the
picked box, at most ``footprint_size ** 2`` cells) are summed again, in a small local table, and
subtracted from every candidate that intersects the picked box. That is O(N * (W^2 + N * A)) per
problem instead of the O(N^2 * A * G^2) of re-summing masks, and runs over all problems at once.

:func:`greedy_assign_rounds` gives the same assignment in rounds: every candidate that no
interacting robot (cell-list neighbours whose boxes can meet) can pre-empt is picked at once, so
big sparse worlds need tens of rounds instead of N steps.
"""

from __future__ import annotations

import torch

from ..world.neighbors import cell_list_pairs, padded_neighbors


def summed_area(x: torch.Tensor) -> torch.Tensor:
    """Zero-padded summed-area table of ``[P, H, W]``: float32 ``[P, H+1, W+1]``.

    float32 holds every count exactly up to 2^24 cells, and its cumsum is several times faster
    than an integer one on the CPU.
    """
    return torch.nn.functional.pad(x.float().cumsum(2).cumsum(1), (1, 0, 1, 0))


def box_sums(sat: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
    """Sum inside inclusive boxes ``[P, M, 4]`` from a summed-area table ``[P, H+1, W+1]``: ``[P, M]``."""
    return _box_sums(sat, *boxes.unbind(-1))


def _box_sums(
    sat: torch.Tensor, r0: torch.Tensor, r1: torch.Tensor, c0: torch.Tensor, c1: torch.Tensor
) -> torch.Tensor:
    """:func:`box_sums` with the box corners given as four ``[P, M]`` tensors."""
    p = sat.shape[0]
    w1 = sat.shape[-1]
    flat = sat.reshape(p, -1)
    r0w, r1w = r0 * w1, (r1 + 1) * w1
    return (
        flat.gather(1, r1w + c1 + 1)
        - flat.gather(1, r0w + c1 + 1)
        - flat.gather(1, r1w + c0)
        + flat.gather(1, r0w + c0)
    )


def initial_values(targets: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
    """Targets inside each candidate box: float ``[P, N, A]`` from targets ``[P, G, G]``, boxes ``[P, N, A, 4]``."""
    p, n, a = boxes.shape[:3]
    return box_sums(summed_area(targets), boxes.reshape(p, n * a, 4)).view(p, n, a)


def _window_shapes(boxes: torch.Tensor) -> list[tuple[int, int]]:
    """Window ``(rows, cols)`` that fits every tall box, and one that fits every wide box."""
    h = boxes[..., 1] - boxes[..., 0] + 1
    w = boxes[..., 3] - boxes[..., 2] + 1
    tall = h >= w
    shapes = []
    for sel in (tall, ~tall):
        if bool(sel.any()):
            shapes.append((int(h[sel].max()), int(w[sel].max())))
        else:
            shapes.append((1, 1))
    return shapes


def greedy_assign(
    targets: torch.Tensor,
    boxes: torch.Tensor,
    active: torch.Tensor | None = None,
    ego: torch.Tensor | None = None,
    values: torch.Tensor | None = None,
    gains: torch.Tensor | None = None,
) -> torch.Tensor:
    """Greedy max-coverage assignment of one box per active robot, batched over P problems.

    Args:
        targets: ``[P, G, G]`` targets of each problem: bool occupancy or integer counts.
        boxes: long ``[P, N, A, 4]`` inclusive candidate boxes ``(r0, r1, c0, c1)`` on the grid.
        active: bool ``[P, N]`` robots that take part (default all); others keep action 0.
        ego: long ``[P]``: stop a problem as soon as this robot is assigned (DG); default none.
        values: float ``[P, N, A]`` targets inside each box, when already known (DG shares one
            table per scene across its sub-problems); computed from ``targets`` otherwise.
        gains: float ``[P, N, A]`` zeros, filled in place (when given) with each robot's marginal
            gain of every action at the moment it is assigned (robots never assigned keep 0).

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
    flat_boxes = boxes.reshape(p, n * a, 4)
    if values is None:
        values = initial_values(targets, boxes)
    values = values.masked_fill(~active[..., None], -1.0)
    # A pick only changes the targets inside its own box: read and clear them through a small
    # window (tall boxes and wide boxes each get a window of their own shape, anchored inside the
    # grid) with one flat gather and one scatter, instead of touching the G x G map.
    shapes = _window_shapes(boxes)
    uncovered = targets.reshape(p * g * g).clone()
    offsets = [
        (torch.arange(wr, device=dev)[:, None] * g + torch.arange(wc, device=dev)).reshape(-1)
        for wr, wc in shapes
    ]
    live = torch.arange(p, device=dev)  # problems still in the working set, as output indices
    slot = torch.arange(p, device=dev)  # each live problem's row in ``uncovered``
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
        todo = ~finished
        actions[live[todo], robot[todo]] = torch.where(zero, 0, action)[todo]
        if gains is not None:
            gains[live[todo], robot[todo]] = values[li, robot][todo].clamp_min(0).to(gains.dtype)
        values[li, robot] = -1
        remaining = remaining - 1
        done = zero | (remaining <= 0)
        if ego is not None:
            done |= robot == ego
        picked = flat_boxes[li, best]  # [L, 4]
        tall = (picked[:, 1] - picked[:, 0]) >= (picked[:, 3] - picked[:, 2])
        dec = torch.zeros(m, n * a, device=dev)
        for sel, (wr, wc), off in zip((tall, ~tall), shapes, offsets, strict=True):
            rows = sel.nonzero().squeeze(1)
            if rows.numel():
                dec[rows] = _cover_window(
                    uncovered, slot[rows], picked[rows], flat_boxes[rows], g, wr, wc, off
                )
        v = values.view(m, n * a)
        finished |= done
        # finished problems keep running on dummy values until removed; they write nothing
        values = torch.where((v >= 0) & ~finished[:, None], v - dec, -1.0).view(m, n, a)
        # drop finished problems once they are a quarter of the working set (copies cost too)
        n_fin = int(finished.sum())
        if n_fin and 4 * n_fin >= m:
            keep = ~finished
            live, values, slot = live[keep], values[keep], slot[keep]
            flat_boxes, remaining, finished = flat_boxes[keep], remaining[keep], finished[keep]
            if ego is not None:
                ego = ego[keep]
    return actions


def _cover_window(
    uncovered: torch.Tensor,
    slot: torch.Tensor,
    picked: torch.Tensor,
    cands: torch.Tensor,
    g: int,
    wr: int,
    wc: int,
    offsets: torch.Tensor,
    box_only: bool = False,
) -> torch.Tensor:
    """Clear the picked boxes ``[K, 4]`` from ``uncovered`` (flat ``[P*G*G]``, in place) and return
    how many of the newly covered targets fall in each candidate box ``cands [K, M, 4]``: ``[K, M]``.

    ``box_only`` writes back only the boxes' cells (picks of one problem in one round have disjoint
    boxes but may have overlapping windows); otherwise the whole window is written (faster)."""
    k = slot.numel()
    r0, r1, c0, c1 = picked.unbind(-1)
    a0, b0 = r0.clamp(max=g - wr), c0.clamp(max=g - wc)  # window anchor inside the grid
    flat_idx = (slot * (g * g) + a0 * g + b0)[:, None] + offsets  # [K, wr*wc]
    wrow = torch.arange(wr, device=slot.device)[None, :] + a0[:, None]
    wcol = torch.arange(wc, device=slot.device)[None, :] + b0[:, None]
    inbox = ((wrow >= r0[:, None]) & (wrow <= r1[:, None]))[:, :, None] & (
        (wcol >= c0[:, None]) & (wcol <= c1[:, None])
    )[:, None, :]
    inbox = inbox.view(k, wr * wc)
    win = uncovered[flat_idx]
    newly = win * inbox  # bool or counts: the targets inside the pick
    if box_only:
        # clear only the picked boxes' own cells: windows of simultaneous picks may overlap
        uncovered[flat_idx[newly != 0]] = 0
    else:
        uncovered[flat_idx] = win * ~inbox
    # newly covered targets inside each candidate's intersection with the pick
    local = summed_area(newly.view(k, wr, wc))
    ir0 = torch.maximum(cands[..., 0], r0[:, None]) - a0[:, None]
    ir1 = torch.minimum(cands[..., 1], r1[:, None]) - a0[:, None]
    ic0 = torch.maximum(cands[..., 2], c0[:, None]) - b0[:, None]
    ic1 = torch.minimum(cands[..., 3], c1[:, None]) - b0[:, None]
    hit = (ir0 <= ir1) & (ic0 <= ic1)
    sums = _box_sums(
        local,
        ir0.clamp_(0, wr - 1),
        ir1.clamp_(0, wr - 1),
        ic0.clamp_(0, wc - 1),
        ic1.clamp_(0, wc - 1),
    )
    return sums * hit


def interaction_pairs(boxes: torch.Tensor) -> torch.Tensor:
    """Robots whose candidate boxes can intersect, by cell list: long ``[2, E]`` (no self-pairs).

    ``boxes [P, N, A, 4]``; node ids ``p * N + i``. Two robots interact when the bounding boxes of
    their candidates intersect (a superset of any two candidates intersecting).
    """
    p, n = boxes.shape[:2]
    lo = boxes[..., [0, 2]].amin(2)  # [P, N, 2] rows, cols
    hi = boxes[..., [1, 3]].amax(2)
    centre2 = lo + hi  # doubled centres: integers
    ext = int((hi - lo).amax()) if boxes.numel() else 0
    # |centre2_i - centre2_j| <= ext_i + ext_j <= 2 ext per axis, so Euclidean <= 2 ext sqrt(2)
    pairs = cell_list_pairs(centre2, 2.0 * ext * 2.0**0.5 + 1e-9)
    lo, hi = lo.reshape(p * n, 2), hi.reshape(p * n, 2)
    s, t = pairs
    hit = ((lo[s] <= hi[t]) & (lo[t] <= hi[s])).all(1)
    return pairs[:, hit]


def greedy_assign_rounds(
    targets: torch.Tensor, boxes: torch.Tensor, pairs: torch.Tensor | None = None
) -> torch.Tensor:
    """The same assignment as :func:`greedy_assign` (every robot active), many picks per round.

    A candidate whose key (value, then lowest robot, then lowest action) beats every candidate of
    every robot it interacts with (:func:`interaction_pairs`) is picked by the sequential greedy
    before any of those, at its current value, and picking it first changes nothing else; so each
    round assigns all such candidates at once (at least the global best). Rounds grow with the
    longest chain of interacting robots, not with N: far fewer steps than N on big sparse worlds.

    Args:
        targets: bool ``[P, G, G]``; boxes: long ``[P, N, A, 4]`` inclusive candidate boxes.
        pairs: interaction edges ``[2, E]`` (node ids ``p * N + i``); computed when not given.

    Returns:
        long ``[P, N]``: each robot's action.
    """
    p, n, a = boxes.shape[:3]
    g = targets.shape[-1]
    dev = boxes.device
    pn = p * n
    actions = torch.zeros(pn, dtype=torch.long, device=dev)
    if pn == 0:
        return actions.view(p, n)
    if pairs is None:
        pairs = interaction_pairs(boxes)
    table = padded_neighbors(pairs, pn, include_self=False)  # [PN, M] interaction neighbours
    m = table.shape[1]
    pad = table < 0
    cand_idx = (table.clamp(min=0)[..., None] * a + torch.arange(a, device=dev)).view(pn, m * a)
    cand_idx = cand_idx.masked_fill(pad.repeat_interleave(a, 1), pn * a)  # dummy slot at the end
    flat_boxes = boxes.reshape(pn * a, 4)
    values = initial_values(targets, boxes).reshape(pn * a)
    values = torch.cat([values, values.new_zeros(1)])  # + the dummy slot padding writes into
    # tie-break keys: larger value first, then lower robot index, then lower action index
    order = (n * a - 1) - torch.arange(n * a, device=dev).repeat(p)  # [PN*A]
    uncovered = targets.reshape(p * g * g).clone()
    shapes = _window_shapes(boxes)
    offsets = [
        (torch.arange(wr, device=dev)[:, None] * g + torch.arange(wc, device=dev)).reshape(-1)
        for wr, wc in shapes
    ]
    open_ = torch.ones(pn, dtype=torch.bool, device=dev)
    src, dst = pairs
    for _ in range(pn):
        key = values[: pn * a].long() * (n * a) + order
        key = key.view(pn, a).masked_fill(~open_[:, None], -1)
        best_key, best_a = key.max(1)
        if int(best_key.max()) < n * a:  # every open robot's best value is 0: all keep action 0
            break
        rival = torch.full((pn,), -1, dtype=torch.long, device=dev)
        rival.scatter_reduce_(0, dst, best_key[src], reduce="amax")
        pick = (best_key > rival) & open_
        k = pick.nonzero().squeeze(1)
        actions[k] = best_a[k]
        open_[k] = False
        nz = k[best_key[k] >= n * a]  # picks that cover something
        if nz.numel() == 0:
            continue
        picked = flat_boxes[nz * a + best_a[nz]]  # [K, 4]
        cands = torch.cat([flat_boxes, flat_boxes[:1]])[cand_idx[nz]]  # [K, M*A, 4]
        dec = torch.zeros(nz.numel(), m * a, device=dev)
        tall = (picked[:, 1] - picked[:, 0]) >= (picked[:, 3] - picked[:, 2])
        slot = nz // n
        for sel, (wr, wc), off in zip((tall, ~tall), shapes, offsets, strict=True):
            rows = sel.nonzero().squeeze(1)
            if rows.numel():
                dec[rows] = _cover_window(
                    uncovered, slot[rows], picked[rows], cands[rows], g, wr, wc, off, box_only=True
                )
        values.index_add_(0, cand_idx[nz].reshape(-1), -dec.reshape(-1))
    return actions.view(p, n)

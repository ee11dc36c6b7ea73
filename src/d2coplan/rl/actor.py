"""A trainable D2CoPlan actor and its critics, as TorchRL modules over :class:`CoverageEnv` keys.

* :class:`D2CoPlanNet` runs a :class:`~d2coplan.nn.D2CoPlan` on what every robot observes
  (``("agents", "window")``, ``"covered_window"``, ``"position"``, ``"graph_shift"``) with
  gradients, for any leading batch dims: ``[..., N, W, W] -> logits [..., N, A]``.
* :func:`make_actor` wraps it as a :class:`~torchrl.modules.ProbabilisticActor` (logits ->
  ``Categorical``) writing ``("agents", "action")`` and its log-probability.
* With ``covered_once`` the actor sees one input more than the imitation planner did: channel 0
  is the window minus what the team covered (exactly the imitation planner's input, see
  :class:`~d2coplan.envs.D2CoPlanPolicy`), channel 1 the covered window itself. The first
  convolution gets that channel with zero weights (:func:`widen_model`), so at init the actor's
  logits -- and its greedy actions -- are the imitation planner's.
* For moving targets :class:`D2CoPlanNet` may hold a DMP (a regime run's ``dmp.pt`` + ``planner.pt``
  pair): it then reads ``("agents", "window_history")`` (with ``covered_once`` minus
  ``("agents", "covered_history")``: only the targets still to cover), the DMP predicts each
  robot's next-step occupancy on its window (:meth:`~d2coplan.nn.dmp.DMP.occupancy_window`, masked
  to the plus window), kept where a target the robot sees can be one step later
  (:func:`~d2coplan.nn.dmp.reach_mask`, ``reach=True``), and that is channel 0: the regime's DMP ->
  planner chain on what each robot observes (exactly, with ``reach=False`` and no covered_once).
* :func:`make_critic`: per-robot features (pooled windows, position, time) into TorchRL's
  :class:`~torchrl.modules.MultiAgentMLP`, ``centralized=True`` (MAPPO) or per robot (IPPO).
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from torch import nn

from ..nn.encoder import CropMapEncoder
from ..nn.model import D2CoPlan
from ..world import WorldConfig, to_edge_index
from ..world.windows import plus_mask
from .belief import chain_map

WINDOW_KEY = ("agents", "window")
HISTORY_KEY = ("agents", "window_history")
COVERED_KEY = ("agents", "covered_window")
COVERED_HISTORY_KEY = ("agents", "covered_history")
POSITION_KEY = ("agents", "position")
SHIFT_KEY = ("agents", "graph_shift")
LOGITS_KEY = ("agents", "logits")
ACTION_KEY = ("agents", "action")
LOG_PROB_KEY = ("agents", "action_log_prob")
VALUE_KEY = ("agents", "state_value")
CRITIC_OBS_KEY = ("agents", "critic_observation")
TIME_KEY = "time"
ALGORITHMS = ("mappo", "ippo")


def first_conv(model: D2CoPlan) -> nn.Conv2d:
    """The convolution that reads the input channels (crop or full encoder)."""
    enc = model.encoder
    convs = getattr(getattr(enc, "cnn", enc), "convs", None)
    if convs is None:
        raise TypeError(f"cannot find the first convolution of encoder {type(enc).__name__}")
    return convs[0]


def has_first_conv(model: D2CoPlan) -> bool:
    """Whether the encoder reads its input channels through a convolution (crop, full)."""
    try:
        first_conv(model)
    except TypeError:
        return False
    return True


def widen_model(model: D2CoPlan, extra: int = 1) -> D2CoPlan:
    """A copy of ``model`` with ``extra`` more input channels whose first-conv weights are zero.

    The copy computes the same logits as ``model`` whatever the extra channels hold.
    """
    if model.spec is None:
        raise ValueError("widen_model needs a D2CoPlan built from factories (with a spec)")
    spec = {**model.spec, "in_channels": int(model.in_channels) + int(extra)}
    wide = D2CoPlan.from_spec(spec)
    state = {k: v.clone() for k, v in model.state_dict().items()}
    name = next(k for k, v in wide.named_parameters() if v is first_conv(wide).weight)
    w = state[name]
    pad = w.new_zeros(w.shape[0], int(extra), *w.shape[2:])
    state[name] = torch.cat([w, pad], dim=1)
    wide.load_state_dict(state)
    return wide


def no_dropout(model: nn.Module) -> nn.Module:
    """Set every ``dropout`` rate of ``model`` to 0 (PPO needs deterministic log-probabilities)."""
    for m in model.modules():
        if isinstance(getattr(m, "dropout", None), float):
            m.dropout = 0.0
    return model


class D2CoPlanNet(nn.Module):
    """D2CoPlan on env keys, with gradients: ``(window, [covered], position, graph_shift) -> logits``.

    ``window`` bool ``[..., N, W, W]``, ``covered`` bool ``[..., N, W, W]`` (``covered_once``),
    ``position`` float ``[..., N, 2]``, ``graph_shift`` float ``[..., N, N]`` -> float
    ``[..., N, A]``. The network's channel 0 is ``window & ~covered`` (the imitation planner's
    input); with ``covered_channel`` channel 1 is ``covered`` (zeros when no covered window is given).

    With a ``dmp`` (moving targets; ``world`` needed) ``window`` is the history
    ``("agents", "window_history")`` ``[..., N, H, W, W]`` of target counts, ``covered_history`` (same
    shape, ``covered_once``) the covered targets in it, and channel 0 is the DMP's next-step
    occupancy probability on the plus window from the history of the uncovered targets only, zero
    (``reach``) farther than ``world.max_speed`` from every uncovered target of the window at ``t``.
    (The design card's DMP gives an empty history ~0.23 on every cell: without ``reach`` a window
    emptied by covering looked worth covering.) ``train_dmp=False`` freezes the DMP (bit for bit).
    """

    def __init__(
        self,
        model: D2CoPlan,
        covered_channel: bool,
        dmp: nn.Module | None = None,
        world: WorldConfig | None = None,
        train_dmp: bool = False,
        reach: bool = True,
    ) -> None:
        super().__init__()
        want = 2 if covered_channel else 1
        if int(model.in_channels) != want:
            raise ValueError(
                f"model.in_channels={model.in_channels}, expected {want} "
                f"(covered_channel={covered_channel}); see widen_model"
            )
        self.model = no_dropout(model)
        self.covered_channel = bool(covered_channel)
        self.dmp, self.world, self.reach = dmp, world, bool(reach)
        if dmp is not None:
            if world is None or not world.moving:
                raise ValueError("a DMP reads target histories: it needs a world with moving=true")
            if int(dmp.in_channels) != int(world.history):
                raise ValueError(
                    f"the DMP reads {dmp.in_channels} history channels but world.history="
                    f"{world.history}"
                )
            self.register_buffer("plus", plus_mask(world), persistent=False)
            dmp.requires_grad_(bool(train_dmp))

    def forward(
        self,
        window: torch.Tensor,
        position: torch.Tensor,
        graph_shift: torch.Tensor,
        covered: torch.Tensor | None = None,
        covered_history: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Logits float ``[..., N, A]`` (see the class docstring for the inputs' shapes)."""
        lead, n, w = position.shape[:-2], position.shape[-2], window.shape[-1]
        m = position[..., 0, 0].numel()
        if self.dmp is not None and covered is not None and covered_history is None:
            raise ValueError(
                "with covered_once a DMP reads the uncovered history: pass covered_history "
                "(('agents', 'covered_history'), [..., N, H, W, W])"
            )
        if self.dmp is None:
            now = window.reshape(m, n, w, w).bool()
        else:
            hist, cells = window.reshape(m * n, -1, w, w), position.reshape(m * n, 2).round().long()
            p = chain_map(self.dmp, hist, cells, self.world, covered_history, self.reach, self.plus)
            now = p.view(m, n, w, w)
        chans = [now]
        if covered is not None:
            cov = covered.reshape(m, n, w, w).bool()
            if self.dmp is None:  # the DMP's input already holds the uncovered targets only
                chans[0] = now & ~cov
        if self.covered_channel:
            chans.append(cov if covered is not None else torch.zeros_like(now, dtype=torch.bool))
        x = torch.stack([c.float() for c in chans], dim=2).reshape(m * n, len(chans), w, w)
        edge_index, edge_weight = to_edge_index(graph_shift.reshape(m, n, n))
        batch = SimpleNamespace(
            local_window=x,
            pos=position.reshape(m * n, 2).float(),
            edge_index=edge_index,
            edge_weight=edge_weight,
        )
        return self.model(batch).view(*lead, n, -1)


def actor_in_keys(covered_once: bool, history: bool = False) -> list[Any]:
    """The env keys the actor reads, in :meth:`D2CoPlanNet.forward`'s argument order
    (``window_history`` instead of ``window`` for a net with a DMP, plus ``covered_history``)."""
    keys: list[Any] = [HISTORY_KEY if history else WINDOW_KEY, POSITION_KEY, SHIFT_KEY]
    if not covered_once:
        return keys
    return [*keys, COVERED_KEY, COVERED_HISTORY_KEY] if history else [*keys, COVERED_KEY]


def make_actor(net: D2CoPlanNet, covered_once: bool) -> Any:
    """``ProbabilisticActor``: ``net``'s logits -> ``Categorical`` -> ``("agents", "action")``.

    Writes ``("agents", "logits")``, ``("agents", "action")`` long ``[..., N]`` and
    ``("agents", "action_log_prob")`` float ``[..., N]``; greedy (argmax) under
    ``set_exploration_type(ExplorationType.DETERMINISTIC)``.
    """
    from torchrl.modules import ProbabilisticActor

    keys = actor_in_keys(covered_once, net.dmp is not None)
    module = TensorDictModule(net, in_keys=keys, out_keys=[LOGITS_KEY])
    return ProbabilisticActor(
        module,
        in_keys={"logits": LOGITS_KEY},
        out_keys=[ACTION_KEY],
        distribution_class=torch.distributions.Categorical,
        return_log_prob=True,
        log_prob_key=LOG_PROB_KEY,
    )


class GreedyPolicy(TensorDictModuleBase):
    """The actor's greedy policy for evaluation: argmax of :class:`D2CoPlanNet`'s logits.

    Reads the actor keys (``covered_window`` only when the env has it) and writes
    ``("agents", "action")`` long ``[..., N]`` and ``("agents", "logits")`` float ``[..., N, A]``.
    """

    def __init__(self, net: D2CoPlanNet, covered_once: bool) -> None:
        super().__init__()
        self.net, self.covered_once = net, bool(covered_once)
        self.in_keys = actor_in_keys(covered_once, net.dmp is not None)
        self.out_keys = [ACTION_KEY, LOGITS_KEY]

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Write greedy actions and logits into ``tensordict``."""
        args = [tensordict[k] for k in self.in_keys]
        logits = self.net(*args)
        tensordict.set(LOGITS_KEY, logits)
        tensordict.set(ACTION_KEY, logits.argmax(-1))
        return tensordict


class CriticFeatures(nn.Module):
    """Per-robot critic inputs: pooled windows, normalised position and the time left.

    ``window`` bool ``[..., N, W, W]``, ``position`` ``[..., N, 2]``, ``time`` long ``[..., 1]``
    (and ``covered`` ``[..., N, W, W]``) -> float ``[..., N, F]`` with
    ``F = (1 + covered) pool^2 + 3``.
    """

    def __init__(self, world: WorldConfig, max_steps: int, covered_once: bool, pool: int = 6):
        super().__init__()
        self.grid, self.max_steps, self.pool = int(world.grid), int(max_steps), int(pool)
        self.covered_once = bool(covered_once)
        self.out_features = (1 + int(covered_once)) * self.pool**2 + 3

    def forward(
        self,
        window: torch.Tensor,
        position: torch.Tensor,
        time: torch.Tensor,
        covered: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Features float ``[..., N, F]``."""
        lead, n, w = position.shape[:-2], position.shape[-2], window.shape[-1]
        win = window.reshape(-1, 1, w, w).float()
        chans = [win]
        if covered is not None:
            cov = covered.reshape(-1, 1, w, w).float()
            chans = [win * (1 - cov), cov]
        pooled = F.adaptive_avg_pool2d(torch.cat(chans, 1), self.pool).flatten(1) * 4.0
        pos = position.reshape(-1, 2).float() / max(self.grid - 1, 1)
        left = 1.0 - time.float() / self.max_steps  # [..., 1]
        left = left.reshape(-1, 1, 1).expand(-1, n, 1).reshape(-1, 1)
        return torch.cat([pooled, pos, left], dim=1).view(*lead, n, -1)


def make_critic(
    world: WorldConfig,
    n_agents: int,
    max_steps: int,
    covered_once: bool,
    algorithm: str = "mappo",
    num_cells: int = 128,
    depth: int = 2,
) -> TensorDictSequential:
    """Value per robot ``("agents", "state_value")`` float ``[..., N, 1]``.

    :class:`CriticFeatures` then TorchRL's ``MultiAgentMLP``: ``centralized=True`` (MAPPO: every
    robot's value reads all robots' features) or ``False`` (IPPO: its own), parameters shared.
    """
    from torchrl.modules import MultiAgentMLP

    if algorithm not in ALGORITHMS:
        raise ValueError(f"algorithm={algorithm!r} is unknown; allowed: {ALGORITHMS}")
    feats = CriticFeatures(world, max_steps, covered_once)
    keys: list[Any] = [WINDOW_KEY, POSITION_KEY, TIME_KEY]
    if covered_once:
        keys.append(COVERED_KEY)
    mlp = MultiAgentMLP(
        n_agent_inputs=feats.out_features,
        n_agent_outputs=1,
        n_agents=int(n_agents),
        centralized=algorithm == "mappo",
        share_params=True,
        depth=int(depth),
        num_cells=int(num_cells),
        activation_class=nn.Tanh,
    )
    return TensorDictSequential(
        TensorDictModule(feats, in_keys=keys, out_keys=[CRITIC_OBS_KEY]),
        TensorDictModule(mlp, in_keys=[CRITIC_OBS_KEY], out_keys=[VALUE_KEY]),
    )


def imitation_net(
    model: D2CoPlan | None,
    world: WorldConfig,
    covered_once: bool,
    seed: int = 0,
    dmp: nn.Module | None = None,
    train_dmp: bool = False,
    reach: bool = True,
) -> D2CoPlanNet:
    """The actor's network: ``model`` (an imitation D2CoPlan, widened for the covered channel)
    or, with ``model=None``, a fresh crop-encoder D2CoPlan (``init=scratch``) seeded by ``seed``;
    behind a copy of ``dmp`` when given (moving targets: a regime run's DMP + planner pair;
    ``reach``: see :class:`D2CoPlanNet`)."""
    if model is None:
        import functools

        torch.manual_seed(int(seed))
        model = D2CoPlan(
            grid=world.grid,
            in_channels=1,
            encoder=functools.partial(CropMapEncoder, channels=[4, 8, 16], kernel_size=3),
            step=world.step,
            sensing_range=world.sensing_range,
        )
    else:
        import copy

        model = copy.deepcopy(model)  # never train the caller's (imitation) network in place
    # the covered window as an extra, zero-weighted conv channel where the encoder has a conv; a
    # parameter-free encoder (the count encoder) still sees it, as channel 0 = window & ~covered
    channel = covered_once and has_first_conv(model)
    if channel:
        model = widen_model(model)
    if dmp is not None:
        import copy

        dmp = copy.deepcopy(dmp).eval()
    return D2CoPlanNet(model, channel, dmp=dmp, world=world, train_dmp=train_dmp, reach=reach)

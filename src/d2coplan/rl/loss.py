"""TorchRL's ``ClipPPOLoss`` with a pull towards a frozen reference policy (the imitation planner).

PPO started from the imitation planner first unlearns it (issue 20). :class:`AnchoredPPOLoss`
is ``ClipPPOLoss`` unchanged -- every key it returns is ClipPPOLoss's, bit for bit -- plus:

* ``loss_kl = kl_weight * KL(reference || policy)`` per robot, averaged over frames and robots
  (``ppo.kl_weight``). The direction is the reference's: ``sum_a p_ref(a) log(p_ref(a) / p(a))``
  is the distillation loss (cross-entropy towards the reference's whole distribution, minus its
  constant entropy), its gradient in the logits is ``softmax(logits) - p_ref``, bounded, and it
  punishes the policy for dropping an action the imitation planner would take.
* ``loss_bc = bc_weight * CE(policy, argmax reference)`` per robot, averaged (``ppo.bc_weight``):
  behaviour cloning towards the reference's greedy action.
* ``kl_reference`` (logged, no gradient): ``KL(reference || policy)`` whenever there is a
  reference, and ``entropy`` (logged, no gradient) of the policy whenever ClipPPOLoss has no
  entropy bonus, so ``ppo.entropy=0`` logs the real entropy instead of 0.

The reference is a frozen copy of the actor's network at the start of the run: parameters with
``requires_grad=False``, never handed to the optimiser, evaluated under ``no_grad``.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.objectives import ClipPPOLoss

from .actor import ACTION_KEY, LOG_PROB_KEY, VALUE_KEY, actor_in_keys
from .env import REWARD_KEY

ACTOR_TERMS = ("loss_objective", "loss_entropy", "loss_kl", "loss_bc")
"""The loss keys that train the actor, in the order they are added (after ``loss_critic``)."""
LOGGED = ("loss_objective", "loss_critic", "entropy", "loss_kl", "loss_bc", "kl_reference")
"""The keys of a loss's output that ``train_rl`` averages per iteration (those present)."""


def frozen_copy(net: nn.Module) -> nn.Module:
    """A copy of ``net`` that never trains: ``requires_grad=False`` everywhere, eval mode."""
    ref = copy.deepcopy(net).eval()
    return ref.requires_grad_(False)


def reference_terms(
    log_p: torch.Tensor, ref_logits: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-robot ``(KL(reference || policy), CE(policy, argmax reference))``, float ``[..., N]``,
    from the policy's log-probabilities and the reference's logits, both ``[..., N, A]``."""
    ref_logp = torch.log_softmax(ref_logits, -1)
    ref_p = ref_logp.exp()
    kl = torch.where(ref_p > 0, ref_p * (ref_logp - log_p), torch.zeros_like(log_p)).sum(-1)
    ce = -log_p.gather(-1, ref_logits.argmax(-1, keepdim=True)).squeeze(-1)
    return kl, ce


class AnchoredPPOLoss(ClipPPOLoss):
    """``ClipPPOLoss`` + ``loss_kl`` / ``loss_bc`` towards ``reference`` (see the module docstring).

    ``reference`` maps the tensors at ``reference_keys`` (the actor's inputs, ``[..., N, ...]``) to
    logits ``[..., N, A]``; ``None`` with both weights 0. Every other keyword is ClipPPOLoss's.
    """

    def __init__(
        self,
        actor_network: Any,
        critic_network: Any,
        *,
        reference: nn.Module | None = None,
        reference_keys: Sequence[Any] = (),
        kl_weight: float = 0.0,
        bc_weight: float = 0.0,
        **kwargs: Any,
    ) -> None:
        for name, w in (("kl_weight", kl_weight), ("bc_weight", bc_weight)):
            if not (math.isfinite(float(w)) and float(w) >= 0):
                raise ValueError(f"{name}={w} is out of range; allowed: finite and >= 0")
        if reference is None and (kl_weight > 0 or bc_weight > 0):
            raise ValueError(
                f"kl_weight={kl_weight}, bc_weight={bc_weight} need a reference policy; "
                "allowed: a reference, or both weights 0"
            )
        super().__init__(actor_network, critic_network, **kwargs)
        if reference is not None:
            if any(p.requires_grad for p in reference.parameters()):
                raise ValueError("the reference policy must be frozen (see frozen_copy)")
            if not reference_keys:
                raise ValueError("a reference policy needs reference_keys (the actor's inputs)")
        self.reference = reference
        self.reference_keys = list(reference_keys)
        self.kl_weight, self.bc_weight = float(kl_weight), float(bc_weight)
        self._dist: Any = None

    def _log_weight(self, tensordict: TensorDictBase, adv_shape: torch.Size) -> Any:
        """ClipPPOLoss's, keeping the current policy's distribution for the terms of ``forward``."""
        out = super()._log_weight(tensordict, adv_shape)
        self._dist = out[1]
        return out

    @torch.no_grad()
    def reference_logits(self, tensordict: TensorDictBase) -> torch.Tensor:
        """The reference's logits on ``tensordict``'s actor inputs: float ``[..., N, A]``."""
        if self.reference is None:
            raise RuntimeError("this loss has no reference policy")
        return self.reference(*[tensordict.get(k) for k in self.reference_keys])

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """ClipPPOLoss's output, plus ``entropy``, ``kl_reference``, ``loss_kl``, ``loss_bc``."""
        self._dist = None
        td_out = super().forward(tensordict)
        dist, self._dist = self._dist, None
        if dist is None:
            raise RuntimeError("ClipPPOLoss did not compute the policy's distribution")
        if "entropy" not in td_out.keys():  # noqa: SIM118 (a TensorDict)
            td_out.set("entropy", dist.entropy().detach().mean())
        if self.reference is None:
            return td_out
        log_p = torch.log_softmax(dist.logits, -1)
        kl, ce = reference_terms(log_p, self.reference_logits(tensordict))
        td_out.set("kl_reference", kl.detach().mean())
        if self.kl_weight > 0:
            td_out.set("loss_kl", self.kl_weight * kl.mean())
        if self.bc_weight > 0:
            td_out.set("loss_bc", self.bc_weight * ce.mean())
        return td_out


def make_loss(
    actor: Any,
    critic: Any,
    ppo: Any,
    reference: nn.Module | None = None,
    covered_once: bool = False,
    history: bool = False,
) -> AnchoredPPOLoss:
    """The run's loss from ``ppo`` (a :class:`~d2coplan.rl.config.PPOConfig`): keys set to the
    env's ``("agents", ...)`` group; ``reference`` reads the actor's inputs."""
    loss = AnchoredPPOLoss(
        actor,
        critic,
        reference=reference,
        reference_keys=actor_in_keys(covered_once, history) if reference is not None else (),
        kl_weight=ppo.kl_weight,
        bc_weight=ppo.bc_weight,
        clip_epsilon=ppo.clip,
        entropy_bonus=ppo.entropy > 0,
        entropy_coeff=ppo.entropy if ppo.entropy > 0 else None,
        normalize_advantage=ppo.normalize_advantage,
        loss_critic_type="l2",
    )
    loss.set_keys(
        reward=REWARD_KEY,
        action=ACTION_KEY,
        sample_log_prob=LOG_PROB_KEY,
        value=VALUE_KEY,
        done=("agents", "done"),
        terminated=("agents", "terminated"),
    )
    return loss

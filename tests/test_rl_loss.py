"""The PPO loss with a pull towards the imitation planner (issue 20): ClipPPOLoss bit for bit at
weight 0, the KL / BC terms against brute force, the frozen reference, the real entropy logged."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch
from torchrl.objectives import ClipPPOLoss, ValueEstimators

import d2coplan.rl.ppo as ppo_module
from d2coplan.nn.checkpoint import read_checkpoint
from d2coplan.rl.actor import (
    ACTION_KEY,
    LOG_PROB_KEY,
    VALUE_KEY,
    actor_in_keys,
    imitation_net,
    make_actor,
    make_critic,
)
from d2coplan.rl.checkpoints import load_rl_planner
from d2coplan.rl.config import CollectorConfig, PPOConfig
from d2coplan.rl.env import REWARD_KEY, make_env
from d2coplan.rl.loss import AnchoredPPOLoss, frozen_copy, make_loss, reference_terms
from d2coplan.rl.ppo import LAST, PLANNER, _expand_done, train_rl
from rl_helpers import WORLD, tiny_checkpoint, tiny_model, tiny_rl_config

PPO = PPOConfig(epochs=1, minibatch=6, critic_warmup=0, lr=1e-3)


def _setup(ppo: PPOConfig = PPO, covered_once: bool = True):
    """Actor, critic, the frozen reference and one batch of 4 episodes x 3 steps with GAE."""
    torch.manual_seed(0)
    net = imitation_net(tiny_model(), WORLD, covered_once)
    actor = make_actor(net, covered_once)
    critic = make_critic(WORLD, 3, 3, covered_once)
    cfg = tiny_rl_config("unused.pt", covered_once=covered_once, ppo=ppo)
    with torch.no_grad():
        data = make_env(cfg, WORLD, 4, 0, 0.1).rollout(3, actor, break_when_any_done=False)
    _expand_done(data)
    return actor, critic, frozen_copy(net), data


def _plain_clip_loss(actor, critic, ppo: PPOConfig) -> ClipPPOLoss:
    """TorchRL's ClipPPOLoss with the run's settings, written out independently of make_loss."""
    loss = ClipPPOLoss(
        actor,
        critic,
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
    loss.make_value_estimator(ValueEstimators.GAE, gamma=ppo.gamma, lmbda=ppo.lmbda)
    return loss


def _grads(loss, td, params) -> tuple[dict, list[torch.Tensor]]:
    """The loss's output on a copy of ``td`` and the gradient of its summed loss terms."""
    out = loss(td.clone())
    total = sum(out[k] for k in out.keys() if k.startswith("loss_"))  # noqa: SIM118
    grads = torch.autograd.grad(total, params, allow_unused=True)
    return out, [
        torch.zeros_like(p) if g is None else g for g, p in zip(grads, params, strict=True)
    ]


@pytest.mark.parametrize("entropy", [0.0, 0.01])
@pytest.mark.parametrize("with_reference", [False, True])
def test_at_weight_zero_the_loss_is_clip_ppo_loss_bit_for_bit(entropy, with_reference, one_thread):
    ppo = dataclasses.replace(PPO, entropy=entropy)
    actor, critic, ref, data = _setup(ppo)
    plain = _plain_clip_loss(actor, critic, ppo)
    with torch.no_grad():
        plain.value_estimator(data, params=plain.critic_network_params)
    td = data.reshape(-1)
    anchored = make_loss(actor, critic, ppo, ref if with_reference else None, True)
    params = [p for p in plain.parameters() if p.requires_grad]
    want, want_g = _grads(plain, td, params)
    got, got_g = _grads(anchored, td, params)
    assert isinstance(anchored, ClipPPOLoss) and len(want.keys()) >= 6
    for k in want.keys():  # noqa: SIM118 (a TensorDict) every key ClipPPOLoss returns, losses and diagnostics
        assert torch.equal(got[k], want[k]), k
    extra = set(got.keys()) - set(want.keys())
    assert not {k for k in extra if k.startswith("loss_")}  # no other loss term at weight 0
    assert ("kl_reference" in extra) == with_reference
    assert all(torch.equal(a, b) for a, b in zip(got_g, want_g, strict=True))
    assert any(g.abs().sum() > 0 for g in want_g)  # the gradients compared are not all zero


def test_kl_and_bc_terms_equal_a_loop_over_robots(one_thread):
    ppo = dataclasses.replace(PPO, kl_weight=0.3, bc_weight=0.7)
    actor, critic, ref, data = _setup(ppo)
    with torch.no_grad():  # move the policy away from the reference, so the KL is not 0
        for p in actor.parameters():
            p.add_(0.05 * torch.randn_like(p))
    loss = make_loss(actor, critic, ppo, ref, True)
    loss.make_value_estimator(ValueEstimators.GAE, gamma=1.0, lmbda=0.95)
    td = data.reshape(-1)
    with torch.no_grad():
        loss.value_estimator(td, params=loss.critic_network_params)
        out = loss(td.clone())
        args = [td[k] for k in actor_in_keys(True)]
        pol = actor.module[0](td.clone())["agents", "logits"]
        reff = ref(*args)
    kls, ces = [], []
    for f in range(pol.shape[0]):
        for r in range(pol.shape[1]):
            lp = [x - math.log(sum(math.exp(y) for y in pol[f, r])) for x in pol[f, r].tolist()]
            lq = [x - math.log(sum(math.exp(y) for y in reff[f, r])) for x in reff[f, r].tolist()]
            kls.append(sum(math.exp(q) * (q - p) for p, q in zip(lp, lq, strict=True)))
            ces.append(-lp[max(range(len(lq)), key=lambda a: lq[a])])
    kl, ce = sum(kls) / len(kls), sum(ces) / len(ces)
    assert kl > 1e-4  # the policy really moved
    torch.testing.assert_close(out["kl_reference"].double(), torch.tensor(kl, dtype=torch.float64))
    torch.testing.assert_close(out["loss_kl"].double(), torch.tensor(0.3 * kl).double())
    torch.testing.assert_close(out["loss_bc"].double(), torch.tensor(0.7 * ce).double())
    k0, c0 = reference_terms(torch.log_softmax(reff, -1), reff)  # the reference against itself
    assert float(k0.abs().max()) < 1e-6 and float(c0.min()) > 0


def _run(tmp_path, name: str, monkeypatch=None, **ppo):
    """One tiny rl run (3 actor iterations of 24 Adam steps); its planner and its reference."""
    refs = []

    def keep(net):
        refs.append(frozen_copy(net))
        return refs[-1]

    if monkeypatch is not None:
        monkeypatch.setattr(ppo_module, "frozen_copy", keep)
    ck = tiny_checkpoint(tmp_path / "planner.pt")
    cfg = tiny_rl_config(
        ck,
        covered_once=True,
        collector=CollectorConfig(num_envs=2, iterations=3),
        ppo=PPOConfig(epochs=4, minibatch=1, critic_warmup=0, lr=1e-3, **ppo),
    )
    hist = train_rl(cfg, tmp_path / name)["history"]
    return load_rl_planner(tmp_path / name / PLANNER)[0], refs, hist


def _states():
    env = make_env(tiny_rl_config("unused.pt", covered_once=True), WORLD, 8, 123, 1.0)
    td = env.rollout(3, break_when_any_done=False)  # random actions: 24 frames of 3 robots
    return [td[k] for k in actor_in_keys(True)]


def test_a_huge_kl_weight_keeps_the_policy_at_the_frozen_imitation_planner(
    tmp_path, monkeypatch, one_thread
):
    """At ``kl_weight=1e6`` the policy stays within the optimiser's step of the reference (Adam
    moves every weight by about ``lr`` per step whatever the loss scale, and the KL's gradient is 0
    at the reference, so logits cannot stay within 1e-4); at weight 0 it drifts 10x further."""
    args = _states()
    start = imitation_net(tiny_model(), WORLD, True)
    with torch.no_grad():
        base = start(*args)
    free, _, _ = _run(tmp_path, "free")
    held, refs, hist = _run(tmp_path, "held", monkeypatch, kl_weight=1e6)
    with torch.no_grad():
        kl_free = reference_terms(torch.log_softmax(free(*args), -1), base)[0].mean()
        kl_held = reference_terms(torch.log_softmax(held(*args), -1), base)[0].mean()
    assert kl_held < kl_free / 10, (float(kl_held), float(kl_free))
    assert all(h["loss_kl"] > 0 and h["kl_reference"] > 0 for h in hist)
    (ref,) = refs  # one frozen reference, never trained: bit for bit the imitation start
    assert not any(p.requires_grad for p in ref.parameters())
    want = start.state_dict()
    assert all(torch.equal(v, want[k]) for k, v in ref.state_dict().items())
    assert any(not torch.equal(v, want[f"model.{k}"]) for k, v in held.model.state_dict().items())


def test_a_huge_bc_weight_pulls_the_policy_to_the_imitation_actions(one_thread):
    """20 Adam steps on one batch: at ``bc_weight=1e6`` the cross-entropy to the reference's argmax
    falls and (nearly) every argmax stays; with the PPO objective alone neither holds."""
    ce, agree = {}, {}
    for w in (0.0, 1e6):
        ppo = dataclasses.replace(PPO, bc_weight=w)
        actor, critic, ref, data = _setup(ppo)
        loss = make_loss(actor, critic, ppo, ref, True)
        loss.make_value_estimator(ValueEstimators.GAE, gamma=1.0, lmbda=0.95)
        td = data.reshape(-1)
        with torch.no_grad():
            loss.value_estimator(td, params=loss.critic_network_params)
            base = loss.reference_logits(td)
        opt = torch.optim.Adam(actor.parameters(), lr=1e-3)
        for _ in range(20):
            out = loss(td.clone())
            (out["loss_objective"] + out.get("loss_bc", 0.0)).backward()
            opt.step()
            opt.zero_grad()
        with torch.no_grad():
            new = actor.module[0](td.clone())["agents", "logits"]
        ce[w] = float(reference_terms(torch.log_softmax(new, -1), base)[1].mean())
        ce["start"] = float(reference_terms(torch.log_softmax(base, -1), base)[1].mean())
        agree[w] = float((new.argmax(-1) == base.argmax(-1)).float().mean())
    assert ce[1e6] < ce["start"] - 0.05 and ce[1e6] < ce[0.0] - 0.05, ce
    assert agree[1e6] >= 0.9 and agree[1e6] > agree[0.0], agree  # the imitation's actions kept


def test_the_real_entropy_is_logged_without_an_entropy_bonus(tmp_path, one_thread):
    """issue 20: ``ppo.entropy=0`` logged ``entropy = 0.0`` every iteration (it was not computed)."""
    actor, critic, _, data = _setup()
    loss = make_loss(actor, critic, PPO)
    loss.make_value_estimator(ValueEstimators.GAE, gamma=1.0, lmbda=0.95)
    td = data.reshape(-1)
    with torch.no_grad():
        loss.value_estimator(td, params=loss.critic_network_params)
        out = loss(td.clone())
        logits = actor.module[0](td.clone())["agents", "logits"]
    want = torch.distributions.Categorical(logits=logits).entropy().mean()
    assert "loss_entropy" not in out.keys() and float(want) > 0.05  # noqa: SIM118
    torch.testing.assert_close(out["entropy"], want)
    _, _, hist = _run(tmp_path, "run")
    assert all(h["entropy"] > 0.05 for h in hist), [h["entropy"] for h in hist]


def test_critic_warmup_leaves_the_actor_bit_for_bit(tmp_path, one_thread):
    ck = tiny_checkpoint(tmp_path / "planner.pt")
    ppo = PPOConfig(epochs=1, minibatch=3, critic_warmup=2, lr=1e-3, kl_weight=1.0, bc_weight=1.0)
    cfg = tiny_rl_config(ck, ppo=ppo, stop_after=2, covered_once=True)
    hist = train_rl(cfg, tmp_path / "run")["history"]
    st = read_checkpoint(tmp_path / "run" / LAST, "rl_state")["state"]
    want = make_actor(imitation_net(tiny_model(), WORLD, True), True).state_dict()
    assert all(torch.equal(v, want[k]) for k, v in st["actor"].items())
    assert [h["actor_trained"] for h in hist] == [0.0, 0.0] and hist[-1]["loss_critic"] > 0


def test_bad_weights_are_refused_naming_value_and_range():
    actor, critic, ref, _ = _setup()
    with pytest.raises(ValueError, match=r"kl_weight=-1\.0 is out of range; allowed: finite"):
        AnchoredPPOLoss(actor, critic, reference=ref, reference_keys=["x"], kl_weight=-1.0)
    with pytest.raises(ValueError, match=r"bc_weight=nan is out of range"):
        AnchoredPPOLoss(actor, critic, reference=ref, reference_keys=["x"], bc_weight=math.nan)
    with pytest.raises(ValueError, match=r"kl_weight=1\.0, bc_weight=0\.0 need a reference"):
        AnchoredPPOLoss(actor, critic, kl_weight=1.0)
    with pytest.raises(ValueError, match="must be frozen"):
        AnchoredPPOLoss(actor, critic, reference=actor.module[0].module, reference_keys=["x"])

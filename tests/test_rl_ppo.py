"""PPO fine-tuning at a tiny scale: it learns, keeps the env specs green, and resumes exactly."""

from __future__ import annotations

import dataclasses
import json

import torch
from torchrl.envs.utils import check_env_specs

from d2coplan.nn.checkpoint import read_checkpoint
from d2coplan.rl.actor import first_conv
from d2coplan.rl.checkpoints import load_rl_planner
from d2coplan.rl.env import make_env
from d2coplan.rl.ppo import LAST, METRICS, PLANNER, train_rl
from rl_helpers import WORLD, tiny_checkpoint, tiny_model, tiny_rl_config


def test_a_few_ppo_iterations_change_the_actor_and_keep_specs_green(tmp_path, one_thread):
    ck = tiny_checkpoint(tmp_path / "planner.pt")
    cfg = tiny_rl_config(ck, covered_once=True)
    env = make_env(cfg, WORLD, 2, 0, 0.1)
    check_env_specs(env)
    metrics = train_rl(cfg, tmp_path / "run")
    check_env_specs(env)
    check_env_specs(make_env(cfg, WORLD, 2, 0, 0.1))
    net, extra = load_rl_planner(tmp_path / "run" / PLANNER)
    assert extra["covered_once"] is True and net.covered_channel
    old = tiny_model().state_dict()
    new = net.model.state_dict()
    changed = [k for k in old if k in new and new[k].shape == old[k].shape]
    assert any(not torch.equal(old[k], new[k]) for k in changed)  # the actor learned
    assert first_conv(net.model).weight[:, 1].abs().sum() > 0  # the covered channel too
    hist = metrics["history"]
    assert [h["iteration"] for h in hist] == [1, 2, 3, 4]
    assert all(h["loss_critic"] > 0 for h in hist)
    assert [h["actor_trained"] for h in hist] == [0.0, 1.0, 1.0, 1.0]  # critic warm-up
    assert json.loads((tmp_path / "run" / METRICS).read_text())["iterations_done"] == 4
    assert (tmp_path / "run" / "learning_curve.png").stat().st_size > 0


def test_resume_continues_the_same_curve(tmp_path, one_thread):
    ck = tiny_checkpoint(tmp_path / "planner.pt")
    cfg = tiny_rl_config(ck, covered_once=True, reward="marginal", algorithm="ippo")
    full = train_rl(cfg, tmp_path / "full")["history"]
    train_rl(dataclasses.replace(cfg, stop_after=2), tmp_path / "part")
    mid = read_checkpoint(tmp_path / "part" / LAST, "rl_state")["state"]
    assert mid["iteration"] == 2
    resumed = train_rl(dataclasses.replace(cfg, resume=True), tmp_path / "part")["history"]
    assert resumed == full  # same seed -> the same numbers, iteration by iteration
    a = read_checkpoint(tmp_path / "full" / LAST, "rl_state")["state"]["actor"]
    b = read_checkpoint(tmp_path / "part" / LAST, "rl_state")["state"]["actor"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    other = train_rl(dataclasses.replace(cfg, seed=1), tmp_path / "other")["history"]
    assert other != full  # the equality above is not vacuous


def test_training_leaves_the_imitation_network_untouched(one_thread):
    from d2coplan.rl.actor import imitation_net

    model = tiny_model()
    before = {k: v.clone() for k, v in model.state_dict().items()}
    net = imitation_net(model, WORLD, False)
    with torch.no_grad():
        for p in net.parameters():
            p.add_(1.0)
    assert all(torch.equal(before[k], v) for k, v in model.state_dict().items())


def test_resume_refuses_other_settings(tmp_path, one_thread):
    import pytest

    ck = tiny_checkpoint(tmp_path / "planner.pt")
    cfg = tiny_rl_config(ck, covered_once=False, stop_after=1)
    train_rl(cfg, tmp_path / "run")
    other = dataclasses.replace(cfg, resume=True, stop_after=None, reward="marginal")
    with pytest.raises(ValueError, match="reward"):
        train_rl(other, tmp_path / "run")


def test_resume_with_another_imitation_checkpoint_or_without_last_pt_is_refused(
    tmp_path, one_thread
):
    """issue 24: another checkpoint= was accepted on resume; no last.pt started fresh silently."""
    import pytest

    ck = tiny_checkpoint(tmp_path / "planner.pt")
    other_ck = tiny_checkpoint(tmp_path / "other.pt", seed=1)
    cfg = tiny_rl_config(ck, covered_once=False, stop_after=1)
    with pytest.raises(FileNotFoundError, match=r"resume=true but .*last\.pt does not exist"):
        train_rl(dataclasses.replace(cfg, resume=True), tmp_path / "empty")
    assert not (tmp_path / "empty" / LAST).exists()
    train_rl(cfg, tmp_path / "run")
    before = (tmp_path / "run" / LAST).read_bytes()
    moved = dataclasses.replace(cfg, resume=True, stop_after=None, checkpoint=str(other_ck))
    with pytest.raises(ValueError, match=r"cannot resume.*checkpoint: saved '.*planner\.pt', now"):
        train_rl(moved, tmp_path / "run")
    lr = dataclasses.replace(cfg, resume=True, ppo=dataclasses.replace(cfg.ppo, clip=0.3))
    with pytest.raises(ValueError, match=r"ppo\.clip: saved 0\.2, now 0\.3"):
        train_rl(lr, tmp_path / "run")
    assert (tmp_path / "run" / LAST).read_bytes() == before
    done = train_rl(dataclasses.replace(cfg, resume=True, stop_after=None), tmp_path / "run")
    assert done["iterations_done"] == 4

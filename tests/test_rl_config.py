"""``conf/rl.yaml`` and ``experiment=closed_loop`` compose into their typed schemas."""

from __future__ import annotations

import pytest
from omegaconf import OmegaConf

from d2coplan.configs import schemas
from d2coplan.hydra_config import compose
from d2coplan.rl.config import RLConfig


def test_rl_config_composes_typed(hydra_conf):
    cfg = compose(["checkpoint=x.pt", "algorithm=ippo", "world.moving=true"], config_name="rl")
    run = OmegaConf.to_object(cfg)
    assert isinstance(run, RLConfig) and run.algorithm == "ippo" and run.world.moving
    assert (None, "rl_schema") in schemas()


@pytest.mark.parametrize("override", ["ppo.clipp=0.1", "collector.iterations=many"])
def test_rl_config_refuses_bad_keys(hydra_conf, override):
    with pytest.raises(Exception, match="clipp|iterations"):
        compose(["checkpoint=x.pt", override], config_name="rl")


def test_imitation_init_needs_a_checkpoint(hydra_conf):
    with pytest.raises(Exception, match="checkpoint"):
        OmegaConf.to_object(compose([], config_name="rl"))


def test_closed_loop_preset_selects_the_experiment(hydra_conf):
    cfg = compose(["experiment=closed_loop", "evaluate.steps=[5]"])
    assert cfg.evaluate.kind == "closed_loop" and list(cfg.evaluate.steps) == [5]
    with pytest.raises(Exception, match="episods"):
        compose(["experiment=closed_loop", "evaluate.episods=3"])


@pytest.mark.parametrize(
    ("override", "pattern"),
    [
        ("ppo.lr=inf", r"ppo\.lr=inf is out of range; allowed: finite and >= 0"),
        ("ppo.critic_lr=inf", r"ppo\.critic_lr=inf is out of range; allowed: finite and > 0"),
        ("ppo.max_grad_norm=nan", r"ppo\.max_grad_norm=nan .*allowed: finite and > 0"),
        ("ppo.max_grad_norm=-1", r"ppo\.max_grad_norm=-1\.0 .*allowed: finite and > 0"),
        ("ppo.entropy=nan", r"ppo\.entropy=nan .*allowed: finite and >= 0"),
        ("ppo.entropy=-1", r"ppo\.entropy=-1\.0 .*allowed: finite and >= 0"),
        ("ppo.reward_scale=-5", r"ppo\.reward_scale=-5\.0 .*allowed: finite and > 0, or 0"),
        ("ppo.clip=nan", r"ppo\.clip=nan .*allowed: \(0, 1\)"),
        ("ppo.critic_warmup=-1", r"ppo\.critic_warmup=-1 .*allowed: >= 0"),
        ("ppo.kl_weight=-1", r"ppo\.kl_weight=-1\.0 is out of range; allowed: finite and >= 0"),
        ("ppo.kl_weight=inf", r"ppo\.kl_weight=inf is out of range; allowed: finite and >= 0"),
        ("ppo.bc_weight=nan", r"ppo\.bc_weight=nan is out of range; allowed: finite and >= 0"),
        ("ppo.bc_weight=-0.5", r"ppo\.bc_weight=-0\.5 is out of range; allowed: finite and >= 0"),
        ("stop_after=-3", r"stop_after=-3 is out of range; allowed: >= 1 or null"),
        ("eval_episodes=-5", r"eval_episodes=-5 is out of range; allowed: >= 0"),
        ("eval_curve_episodes=0", r"eval_curve_episodes=0 .*allowed: >= 1"),
        ("eval_every=-1", r"eval_every=-1 .*allowed: >= 0"),
        ("checkpoint_every=0", r"checkpoint_every=0 .*allowed: >= 1"),
        ("threads=0", r"threads=0 .*allowed: >= 1 or null"),
        ("seed=1099511627777", r"seed=1099511627777 .*allowed: \[-1099511627776, 1099511627776\]"),
        ("logger=bogus", r"logger='bogus' is unknown; allowed: \['csv'"),
        ("max_steps=0", r"max_steps=0 .*allowed: >= 1"),
        ("n_robots=0", r"n_robots=0 .*allowed: >= 1"),
        ("collector.num_envs=0", r"collector\.num_envs=0 .*allowed: >= 1"),
        ("ppo.critic_warmup=60", r"ppo\.critic_warmup=60 with collector\.iterations=60: the actor"),
    ],
)
def test_every_rl_value_that_cannot_train_is_refused_naming_key_value_and_range(
    hydra_conf, override, pattern
):
    """issue 24: ppo.lr=inf saved non-finite weights; max_grad_norm=-1 flipped every gradient."""
    with pytest.raises(Exception, match=pattern):
        OmegaConf.to_object(compose(["checkpoint=x.pt", override], config_name="rl"))


def test_scratch_with_a_checkpoint_is_refused_instead_of_ignoring_it(hydra_conf):
    with pytest.raises(Exception, match=r"init=scratch .*checkpoint=/nonexistent\.pt would be"):
        OmegaConf.to_object(
            compose(["init=scratch", "checkpoint=/nonexistent.pt"], config_name="rl")
        )
    assert OmegaConf.to_object(compose(["init=scratch"], config_name="rl")).init == "scratch"
    with pytest.raises(Exception, match=r"ppo\.kl_weight=0\.1 pulls .*init=scratch has none"):
        OmegaConf.to_object(compose(["init=scratch", "ppo.kl_weight=0.1"], config_name="rl"))
    ok = compose(["checkpoint=x.pt", "ppo.kl_weight=0.1", "ppo.bc_weight=2"], config_name="rl")
    assert (OmegaConf.to_object(ok).ppo.kl_weight, OmegaConf.to_object(ok).ppo.bc_weight) == (
        0.1,
        2,
    )


def test_rl_loads_the_imitation_checkpoint_with_the_trusted_modules(tmp_path, monkeypatch) -> None:
    """A custom-layer checkpoint fine-tunes: ``trusted_modules`` reaches the one planner loader."""
    import d2coplan.rl.ppo as ppo
    from rl_helpers import tiny_checkpoint, tiny_rl_config

    seen = []

    def spy(path, world, trusted_modules=()):
        seen.append(tuple(trusted_modules))
        raise RuntimeError("stop here")

    monkeypatch.setattr(ppo, "load_imitation", spy)
    ck = tiny_checkpoint(tmp_path / "planner.pt")
    with pytest.raises(RuntimeError, match="stop here"):
        ppo.train_rl(tiny_rl_config(ck, trusted_modules=["my_layer"]), tmp_path / "run")
    assert seen == [("my_layer",)]
    assert compose(["checkpoint=x.pt"], config_name="rl").trusted_modules == []

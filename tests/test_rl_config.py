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

"""The house rules of issue 9, checked on the source tree.

* Below the entry points only the loader (``hydra_config.py``, with the ConfigStore schemas of
  ``configs.py``) touches a ``DictConfig``; Hydra callbacks may keep it in their signature.
* No library module imports an entry point.
* No module is much over 350 lines.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

import d2coplan

SRC = Path(d2coplan.__file__).parent

ENTRY_POINTS = {"train.py", "evaluate.py", "data/__main__.py", "export.py", "rl/__main__.py"}
"""``python -m d2coplan.<name>`` commands: they compose a config and call the library."""

LOADER = {"hydra_config.py", "configs.py", "config/loader.py", "config/store.py", "config/types.py"}
"""The loader and the ConfigStore registration."""

PENDING: dict[str, str] = {}
"""Files other engineers are editing now that still convert an OmegaConf node passed in by a
caller; each entry goes when its file stops doing so (see the test below that says when)."""

MAX_LINES = 360
"""Issue 9: no module over ~350 lines."""

CONFIG_WORDS = re.compile(r"DictConfig|ListConfig|OmegaConf|omegaconf")
CALLBACK_LINE = re.compile(
    r"^\s*(from omegaconf import DictConfig|def on_\w+\(self, config: DictConfig\b.*)$"
)
"""What a Hydra callback module may say: import DictConfig and name it in ``on_*`` signatures."""

IMPORTS_ENTRY_POINT = re.compile(
    r"^\s*(from\s+\.+(train|evaluate|export|__main__|data\.__main__)\s+import\b"
    r"|from\s+\.+(data)?\s+import\s+[^#\n]*\b(train|evaluate|export|__main__)\b"
    r"|from\s+d2coplan\.(train|evaluate|export|data\.__main__)\s+import\b"
    r"|from\s+d2coplan\s+import\s+[^#\n]*\b(train|evaluate|export)\b"
    r"|import\s+d2coplan\.(train|evaluate|export|data\.__main__)\b)",
    re.MULTILINE,
)


def _modules() -> list[str]:
    return sorted(p.relative_to(SRC).as_posix() for p in SRC.rglob("*.py"))


def config_lines(text: str) -> list[str]:
    """Lines of ``text`` that name OmegaConf or a DictConfig, except Hydra callback signatures."""
    return [
        line.strip()
        for line in text.splitlines()
        if CONFIG_WORDS.search(line) and not CALLBACK_LINE.match(line)
    ]


def _config_lines(rel: str) -> list[str]:
    return config_lines((SRC / rel).read_text())


def test_the_module_list_sees_the_whole_package() -> None:
    mods = _modules()
    assert {"hydra_config.py", "experiments/report/parts.py", "regimes/base.py"} <= set(mods)
    assert (ENTRY_POINTS | LOADER | set(PENDING)) <= set(mods)


def test_config_lines_flags_a_dictconfig_but_not_a_callback_signature() -> None:
    text = (
        "from omegaconf import DictConfig\n"
        "def run(cfg: DictConfig, out) -> None:\n"
        "    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:\n"
        "    x = OmegaConf.to_container(cfg)\n"
        "    y = 1\n"
    )
    assert config_lines(text) == [
        "def run(cfg: DictConfig, out) -> None:",
        "x = OmegaConf.to_container(cfg)",
    ]


def test_only_entry_points_and_the_loader_touch_a_dictconfig() -> None:
    allowed = ENTRY_POINTS | LOADER | set(PENDING)
    found = {
        rel: lines for rel in _modules() if rel not in allowed if (lines := _config_lines(rel))
    }
    assert found == {}, (
        "DictConfig/OmegaConf below the entry points: take the typed Config from "
        f"d2coplan.hydra_config.load / compose_config instead: {found}"
    )


@pytest.mark.parametrize("rel", sorted(PENDING))
def test_pending_exemptions_are_still_needed(rel: str) -> None:
    assert _config_lines(rel), f"{rel} no longer touches OmegaConf: remove it from PENDING"


def test_the_entry_point_pattern_matches_imports_of_entry_points_only() -> None:
    hits = [
        "from .train import main",
        "from ..train import train_planner",
        "    from ..evaluate import run",
        "from d2coplan.train import main",
        "from . import train",
        "from ..data.__main__ import main",
        "import d2coplan.evaluate",
    ]
    misses = [
        "from .training import fit",
        "from ..training.loop import fit",
        "from .evaluation import paired_bootstrap",
        "from . import experiments",
        "import d2coplan.training",
    ]
    assert all(IMPORTS_ENTRY_POINT.search(s) for s in hits), hits
    assert not any(IMPORTS_ENTRY_POINT.search(s) for s in misses), misses


def test_no_library_module_imports_an_entry_point() -> None:
    found = {
        rel: [m.group(0).strip() for m in IMPORTS_ENTRY_POINT.finditer((SRC / rel).read_text())]
        for rel in _modules()
        if rel not in ENTRY_POINTS
    }
    found = {rel: hits for rel, hits in found.items() if hits}
    assert found == {}, f"library modules import an entry point: {found}"


ONE_FILE = {
    "deploy/robot.py": "the robot runtime is one file that the export copies beside the programs"
}
"""Modules that must stay one file, with the reason."""


def test_no_module_is_much_over_350_lines() -> None:
    sizes = {rel: len((SRC / rel).read_text().splitlines()) for rel in _modules()}
    big = {rel: n for rel, n in sizes.items() if n > MAX_LINES and rel not in ONE_FILE}
    assert big == {}, f"modules over {MAX_LINES} lines (split them): {big}"


# ------------------------------------------------------------------ the loader's typed helpers


@pytest.fixture(scope="module")
def config():
    from d2coplan.hydra_config import compose_config

    return compose_config([])


def test_patched_checks_converts_and_copies(config) -> None:
    from d2coplan.hydra_config import patched

    before = config.train.epochs
    train = patched(config.train, {"epochs": str(before + 2)}, "train")  # converted like Hydra
    assert train.epochs == before + 2 and type(train) is type(config.train)
    assert config.train.epochs == before  # the input is not modified
    assert patched(config.train, {}, "train") is config.train
    with pytest.raises(ValueError, match="invalid train: .*'abc'"):
        patched(config.train, {"epochs": "abc"}, "train")
    with pytest.raises(ValueError, match=r"unknown world key\(s\) \['gird'\]"):
        patched(config, {"world": {"gird": 3}})
    with pytest.raises(ValueError, match=r"unknown report.planner.gnn key\(s\) \['feature'\]"):
        patched(config.planner, {"gnn": {"feature": [3]}}, "report.planner")
    with pytest.raises(ValueError, match=r"data.n_scenes=2 is out of range"):  # __post_init__ runs
        patched(config.data, {"n_scenes": 2}, "data")


def test_patched_switches_a_component_to_the_schema_of_its_new_target(hydra_conf) -> None:
    from d2coplan.hydra_config import compose_config, patched
    from d2coplan.nn.configs import CropEncoderConfig, FullEncoderConfig

    config = compose_config(["planner/encoder=crop"])
    assert type(config.planner.encoder) is CropEncoderConfig
    full = "d2coplan.nn.FullMapEncoder"
    planner = patched(
        config.planner, {"encoder": {"_target_": full, "sparse_first_conv": False}}, "planner"
    )
    assert type(planner.encoder) is FullEncoderConfig
    assert planner.encoder.sparse_first_conv is False
    assert planner.encoder.channels == config.planner.encoder.channels  # kept from the crop one
    assert planner.gnn == config.planner.gnn
    assert type(config.planner.encoder) is CropEncoderConfig


def test_override_survives_compose_for_any_path(tmp_path) -> None:
    from d2coplan.hydra_config import compose_config, override

    for path in (str(tmp_path / "plain"), str(tmp_path / "a b=c,d'e")):
        assert compose_config([override("data.cache_dir", path)]).data.cache_dir == path
    assert compose_config([override("data.cache_dir", None)]).data.cache_dir is None
    assert override("train.progress", False) == "train.progress=false"


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["evaluate.planners=[expert,greedy]"], "greedy"),
        (["evaluate.trials=0"], "evaluate.trials"),
        (["experiment=rollout", "evaluate.steps=0"], "evaluate.steps=0"),
        (["experiment=rollout", "evaluate.planners=[dgg]"], "dgg"),
        (["experiment=rollout", "evaluate.episode=8"], "evaluate.episode=8"),
        (["experiment=dmp", "evaluate.regimes=[frozn]"], "frozn"),
        (["experiment=dmp", "evaluate.regimes=[]"], "evaluate.regimes"),
        (["experiment=generalization_robots", "evaluate.axis=speed"], "evaluate.axis"),
        (["experiment=report", "report=tiny", "report.parts=[table3]"], "table3"),
    ],
)
def test_experiment_options_are_checked_when_loaded(overrides, message) -> None:
    from d2coplan.hydra_config import compose, load

    with pytest.raises(ValueError, match=re.escape(message)):
        load(compose(overrides))


def test_every_experiment_gets_its_typed_options() -> None:
    from d2coplan.experiments import EXPERIMENTS
    from d2coplan.hydra_config import compose_config

    presets = {"generalization": "experiment=generalization_robots"}
    for kind, entry in EXPERIMENTS.items():
        config = compose_config([presets.get(kind, f"evaluate={kind}")])
        assert isinstance(config.evaluate, entry.config), kind
        assert config.evaluate.kind == kind


def test_an_experiment_refuses_the_options_of_another(config, tmp_path) -> None:
    from d2coplan import experiments

    with pytest.raises(ValueError, match="evaluate.kind=rollout but the evaluate options are"):
        experiments.run("rollout", config, tmp_path)

"""The layers contract: every import of a d2coplan module points down the list below.

Read from the source with ``ast`` (every import statement: module level, inside functions and under
``TYPE_CHECKING``), so nothing can hide an edge of the dependency graph. A module may import its
own layer and the layers under it; an import of a layer above fails with the importing file, the
line and both layers named. The whole graph has no cycle, and a d2coplan import inside a function
needs an entry in :data:`LAZY_ALLOWED` (with the reason).
"""

from __future__ import annotations

import ast
import shutil
from collections import defaultdict
from pathlib import Path

import d2coplan

SRC = Path(d2coplan.__file__).parent

LAYERS: list[tuple[str, ...]] = [
    # foundations: files, paths, seeds, progress bars, torch.distributed, plot styles
    ("d2coplan", "d2coplan.files", "d2coplan.paths", "d2coplan.seeds", "d2coplan.progress"),
    ("d2coplan.memory", "d2coplan.runlock", "d2coplan.run_config"),  # sizes, run locks, resume keys
    ("d2coplan.distributed", "d2coplan.plotting"),
    ("d2coplan.world",),  # scenes, footprints, maps, the communication graph, motion
    ("d2coplan.nn",),  # modules, their config dataclasses and specs, the checkpoint format
    ("d2coplan.batch",),  # scenes -> PyG batches
    ("d2coplan.planners",),  # Expert, DG, Random, the learned planner; the planner registry
    ("d2coplan.data",),  # Expert-labelled datasets
    ("d2coplan.envs",),  # the TorchRL env and its policies
    ("d2coplan.deploy",),  # per-robot programs and their runtime
    ("d2coplan.training",),  # TrainConfig and the Trainer
    ("d2coplan.mappers",),  # observations -> the planner's map
    ("d2coplan.regimes",),  # how the DMP and the planner learn together
    ("d2coplan.evaluation",),  # one-step and closed-loop scoring, paired intervals
    ("d2coplan.config.types",),  # the typed run config
    ("d2coplan.pipeline", "d2coplan.reuse"),  # planner training, the model cache, regime runs
    ("d2coplan.rl",),  # PPO fine-tuning
    ("d2coplan.config",),  # ConfigStore schemas and the loader (Hydra composition)
    ("d2coplan.experiments",),  # evaluation experiments and the report
    ("d2coplan.configs", "d2coplan.hydra_config"),  # public faces of the config layer
    # entry points: python -m d2coplan.<name>
    (
        "d2coplan.train",
        "d2coplan.evaluate",
        "d2coplan.export",
        "d2coplan.data.__main__",
        "d2coplan.rl.__main__",
        "d2coplan.deploy.teamcheck",  # make robot-check: writes a team for the torch-free venv
    ),
]
"""Bottom to top; a module belongs to the layer of its longest listed prefix."""

LAZY_ALLOWED: dict[str, str] = {
    "deploy/__init__.py:__getattr__": "names load on first use, so that importing the robot "
    "runtime (deploy/robot.py: numpy + onnxruntime) pulls in no torch",
    "config/loader.py:import_plugins": "imports the user's own mapper/regime module that the "
    "user's config names, so that it registers itself (never a checkpoint's)",
    "nn/specs.py:resolve_target": "imports a component's module only when the caller trusts it "
    "(planner.trusted_modules); nothing else a file names is ever imported",
}
"""``"file.py:function"`` -> why that function imports a module inside its body: a d2coplan import
statement, or any ``importlib.import_module`` call (at most 10 entries; optional heavy third-party
imports such as matplotlib may stay lazy without one)."""


def module_files(src: Path) -> dict[str, Path]:
    """Dotted module name -> file, for every ``.py`` under the package folder ``src``."""
    out = {}
    for f in sorted(src.rglob("*.py")):
        parts = ["d2coplan", *f.relative_to(src).with_suffix("").parts]
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = f
    return out


def layer_of(module: str) -> int:
    """Index of ``module``'s layer in :data:`LAYERS` (longest matching prefix)."""
    best, best_len = -1, -1
    for i, names in enumerate(LAYERS):
        for name in names:
            if (module == name or module.startswith(name + ".")) and len(name) > best_len:
                best, best_len = i, len(name)
    if best < 0:
        raise KeyError(f"{module} belongs to no layer: add it to LAYERS")
    return best


def _targets(module: str, is_pkg: bool, node: ast.AST, mods: dict[str, Path]) -> list[str]:
    """The d2coplan modules an import statement loads (``from x import y``: ``x.y`` if a module)."""
    if isinstance(node, ast.Import):
        names = [a.name for a in node.names]
    else:
        assert isinstance(node, ast.ImportFrom)
        if node.level:
            base = module.split(".")
            base = base if is_pkg else base[:-1]
            base = base[: len(base) - (node.level - 1)]
            name = ".".join(base + ([node.module] if node.module else []))
        else:
            name = node.module or ""
        names = [f"{name}.{a.name}" if f"{name}.{a.name}" in mods else name for a in node.names]
    return [n for n in names if n == "d2coplan" or n.startswith("d2coplan.")]


def imports(src: Path) -> list[tuple[str, str, int, str | None]]:
    """Every ``(importer, imported, line, enclosing function or None)`` of d2coplan modules."""
    mods = module_files(src)
    out = []
    for module, f in mods.items():
        tree = ast.parse(f.read_text())
        funcs: dict[int, str] = {}
        for fn in ast.walk(tree):
            if isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef):
                for node in ast.walk(fn):
                    funcs.setdefault(id(node), fn.name)
        for node in ast.walk(tree):
            if isinstance(node, ast.Import | ast.ImportFrom):
                for t in _targets(module, f.name == "__init__.py", node, mods):
                    out.append((module, t, node.lineno, funcs.get(id(node))))
    return out


def upward_imports(src: Path) -> list[str]:
    """``file:line importer -> imported`` for every import of a layer above the importer's."""
    bad = []
    for importer, imported, line, _ in imports(src):
        lo, hi = layer_of(importer), layer_of(imported)
        if hi > lo:
            bad.append(
                f"{importer}:{line} imports {imported} (layer {hi} {LAYERS[hi][0]} is above "
                f"layer {lo} {LAYERS[lo][0]})"
            )
    return bad


def cycles(src: Path) -> list[list[str]]:
    """Strongly connected components of more than one module in the whole import graph."""
    mods = module_files(src)
    edges: dict[str, set[str]] = defaultdict(set)
    for importer, imported, _, _ in imports(src):
        if imported not in mods or imported == importer:
            continue
        edges[importer].add(imported)
        parts = imported.split(".")
        for k in range(1, len(parts)):  # importing a.b.c runs a and a.b first
            pkg = ".".join(parts[:k])
            if pkg in mods and not importer.startswith(pkg + ".") and pkg != importer:
                edges[importer].add(pkg)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(edges[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(mods):
        if v not in index:
            visit(v)
    return found


def lazy_imports(src: Path) -> list[str]:
    """``file.py:function`` of every d2coplan import inside a function body, and of every
    ``importlib.import_module`` call (an import the graph above cannot see)."""
    mods = module_files(src)
    out = []
    for importer, _, _, func in imports(src):
        if func is not None:
            rel = mods[importer].relative_to(src).as_posix()
            out.append(f"{rel}:{func}")
    for f in mods.values():
        tree = ast.parse(f.read_text())
        for fn in ast.walk(tree):
            if isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef):
                for node in ast.walk(fn):
                    call = node.func if isinstance(node, ast.Call) else None
                    if isinstance(call, ast.Attribute) and call.attr == "import_module":
                        out.append(f"{f.relative_to(src).as_posix()}:{fn.name}")
    return sorted(set(out))


def test_every_module_belongs_to_a_layer() -> None:
    for module in module_files(SRC):
        layer_of(module)


def test_every_import_points_down() -> None:
    assert upward_imports(SRC) == []


def test_no_import_cycle_at_run_time_or_under_type_checking() -> None:
    assert cycles(SRC) == []


def test_function_level_imports_are_allow_listed() -> None:
    assert len(LAZY_ALLOWED) <= 10
    assert [f for f in lazy_imports(SRC) if f not in LAZY_ALLOWED] == []
    assert sorted(set(LAZY_ALLOWED) - set(lazy_imports(SRC))) == []  # no stale entry


def _planted(tmp_path: Path, rel: str, text: str) -> Path:
    """A copy of the package with ``text`` appended to ``rel``."""
    copy = tmp_path / "d2coplan"
    shutil.copytree(SRC, copy, ignore=shutil.ignore_patterns("__pycache__", "conf"))
    with open(copy / rel, "a") as f:
        f.write(text)
    return copy


def test_the_contract_fails_on_a_planted_upward_import(tmp_path: Path) -> None:
    copy = _planted(tmp_path, "world/geometry.py", "\nfrom ..experiments import EXPERIMENTS\n")
    bad = upward_imports(copy)
    assert len(bad) == 1 and bad[0].startswith("d2coplan.world.geometry:")
    assert "d2coplan.experiments" in bad[0]


def test_the_contract_fails_on_a_planted_cycle_and_lazy_import(tmp_path: Path) -> None:
    text = "\n\ndef _late():\n    from .graph import lambda_max\n\n    return lambda_max\n"
    copy = _planted(tmp_path, "world/neighbors.py", text)
    assert cycles(copy) == [["d2coplan.world.graph", "d2coplan.world.neighbors"]]
    assert [f for f in lazy_imports(copy) if f not in LAZY_ALLOWED] == ["world/neighbors.py:_late"]
    hidden = "\n\ndef _hidden():\n    import importlib\n\n    return importlib.import_module('d2coplan')\n"
    copy2 = _planted(tmp_path / "c", "nn/head.py", hidden)
    assert "nn/head.py:_hidden" in lazy_imports(copy2)
    type_checking = "\nfrom typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .. import rl\n"
    assert upward_imports(_planted(tmp_path / "b", "nn/head.py", type_checking))

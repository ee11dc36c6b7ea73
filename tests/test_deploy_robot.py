"""A robot needs no torch: the runtime's import chain is numpy + onnxruntime, and the copy that the
export writes beside the programs runs a team on its own."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.usefixtures("one_thread")

ROBOT = Path(__file__).resolve().parents[1] / "src" / "d2coplan" / "deploy" / "robot.py"


def package_env() -> dict[str, str]:
    import os

    import d2coplan

    src = str(Path(d2coplan.__file__).resolve().parents[1])
    return {**os.environ, "PYTHONPATH": os.pathsep.join([src, os.environ.get("PYTHONPATH", "")])}


def run(code: str, cwd: Path | None = None) -> str:
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=cwd,
        env=package_env(),
    )
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout


def test_importing_the_robot_runtime_imports_no_torch() -> None:
    heavy = ("torch", "torch_geometric", "omegaconf", "hydra", "tensordict", "torchrl")
    out = run(
        "import sys, d2coplan.deploy.robot as r; "
        f"print(sorted(m for m in sys.modules if m.split('.')[0] in {heavy!r}))"
    )
    assert out.strip() == "[]"


def test_robot_file_imports_only_stdlib_numpy_and_onnxruntime() -> None:
    allowed = set(sys.stdlib_module_names) | {"numpy", "onnxruntime", "__future__"}
    tree = ast.parse(ROBOT.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, "robot.py must not import from its package"
            names.add(str(node.module).split(".")[0])
    assert names <= allowed, names - allowed


def test_the_copied_runtime_runs_a_team_without_torch(tmp_path: Path) -> None:
    pytest.importorskip("onnxruntime")
    pytest.importorskip("onnxscript")
    from d2coplan.deploy.teamcheck import write_team

    npz = write_team(tmp_path, robots=20, seed=3)
    programs = tmp_path / "programs"
    assert (programs / "robot.py").read_bytes() == ROBOT.read_bytes()
    # the copy alone, from its own folder: no d2coplan on the path, torch never imported
    code = (
        "import sys; sys.path = [p for p in sys.path if 'src' not in p]; sys.path.insert(0, 'programs'); "
        "import robot; rc = robot.check('programs', 'team.npz'); "
        "assert 'torch' not in sys.modules and 'd2coplan' not in sys.modules; sys.exit(rc)"
    )
    out = run(code, cwd=tmp_path)
    assert "20/20 robots match" in out, out
    assert npz.is_file()

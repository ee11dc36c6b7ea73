"""Loading a programs folder never runs code, and every manifest field is checked at load."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import pickle
import shutil
import zipfile
from pathlib import Path

import pytest
import torch

from d2coplan.deploy import RobotPrograms, export_planner
from d2coplan.deploy.robot import ManifestError, Programs
from d2coplan.deploy.runtime import UnsafeProgramError
from d2coplan.nn import D2CoPlan

pytestmark = pytest.mark.usefixtures("one_thread")

TINY_KW = {"grid": 40, "step": 8, "sensing_range": 3, "encoder": "crop", "gnn_features": (8, 6)}


@pytest.fixture(scope="module")
def exported(tmp_path_factory) -> Path:
    torch.manual_seed(0)
    out = tmp_path_factory.mktemp("programs")
    export_planner(D2CoPlan(**TINY_KW).eval(), out, max_neighbours=4, formats=["torch", "onnx"])
    return out


def copy_of(exported: Path, tmp_path: Path) -> Path:
    folder = tmp_path / "programs"
    shutil.copytree(exported, folder)
    return folder


class RunsCode:
    """A pickle that runs a shell command when unpickled."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def rewrite_pt2(path: Path, change) -> None:
    """Rewrite a .pt2 archive's members through ``change(name, data) -> data``."""
    with zipfile.ZipFile(path) as zf:
        members = [(i.filename, zf.read(i.filename)) for i in zf.infolist()]
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in members:
            zf.writestr(name, change(name, data))


def reseal(folder: Path) -> None:
    """Recompute every SHA-256 in the manifest (what an attacker who can write the folder does)."""
    path = folder / "manifest.json"
    m = json.loads(path.read_text())
    for s in m["stages"]:
        for entry in s["files"].values():
            entry["sha256"] = hashlib.sha256((folder / entry["path"]).read_bytes()).hexdigest()
    path.write_text(json.dumps(m))


def poison_weights(marker: Path):
    def change(name: str, data: bytes) -> bytes:
        if name.endswith("data/weights/model_weights_config.json"):
            config = json.loads(data)
            first = next(iter(config["config"].values()))
            first["use_pickle"] = True
            return json.dumps(config).encode()
        if name.endswith("data/weights/weight_0"):
            return pickle.dumps(RunsCode(marker))
        return data

    return change


def poison_sample_inputs(marker: Path):
    def change(name: str, data: bytes) -> bytes:
        return pickle.dumps(RunsCode(marker)) if name.endswith("sample_inputs/model.pt") else data

    return change


@pytest.mark.parametrize(
    "poison", [poison_weights, poison_sample_inputs], ids=["weights", "sample_inputs"]
)
def test_code_running_pt2_runs_nothing(exported: Path, tmp_path: Path, poison) -> None:
    folder = copy_of(exported, tmp_path)
    marker = tmp_path / "pwned"
    rewrite_pt2(folder / "torch" / "encode.pt2", poison(marker))
    reseal(folder)
    with pytest.raises(UnsafeProgramError, match="encode.pt2"):
        RobotPrograms(folder, "torch")
    assert not marker.exists()
    RobotPrograms(folder, "onnx")  # the other backend's files are untouched


def test_the_payload_would_run_without_the_check(exported: Path, tmp_path: Path) -> None:
    """The poisoned file of the test above really runs its command in torch.export.load."""
    folder = copy_of(exported, tmp_path)
    marker = tmp_path / "pwned"
    rewrite_pt2(folder / "torch" / "encode.pt2", poison_weights(marker))
    with contextlib.suppress(Exception):
        torch.export.load(str(folder / "torch" / "encode.pt2"))
    assert marker.exists()


def test_extra_archive_member_is_refused(exported: Path, tmp_path: Path) -> None:
    folder = copy_of(exported, tmp_path)
    path = folder / "torch" / "hop1.pt2"
    with zipfile.ZipFile(path, "a") as zf:
        root = zf.namelist()[0].split("/", 1)[0]
        zf.writestr(f"{root}/serialized_state_dict.pt", b"x")
    reseal(folder)
    with pytest.raises(UnsafeProgramError, match="serialized_state_dict.pt"):
        RobotPrograms(folder, "torch")


def edit_manifest(folder: Path, change) -> Path:
    path = folder / "manifest.json"
    m = json.loads(path.read_text())
    change(m)
    path.write_text(json.dumps(m))
    return path


BAD = {
    "path_outside": (
        lambda m: m["stages"][1]["files"]["onnx"].update(path="../../evil.onnx"),
        r"stages\[1\]\.files\.onnx\.path='\.\./\.\./evil\.onnx' leaves the folder",
    ),
    "absolute_path": (
        lambda m: m["stages"][0]["files"]["torch"].update(path="/etc/passwd"),
        r"stages\[0\]\.files\.torch\.path='/etc/passwd' is not a relative path",
    ),
    "max_neighbours_negative": (
        lambda m: m.update(max_neighbours=-1),
        r"max_neighbours=-1 is out of range; allowed: an integer in 1\.\.4096",
    ),
    "stages_empty": (lambda m: m.update(stages=[]), r"stages=\[\] must be a non-empty list"),
    "shape_mismatch": (
        lambda m: m["stages"][1]["inputs"][1].update(shape=[4, 999]),
        r"stages\[1\]\.inputs\[1\]\.shape=\[4, 999\] does not fit",
    ),
    "format": (lambda m: m.update(format="other"), r"format='other'"),
}


@pytest.mark.parametrize("case", sorted(BAD))
@pytest.mark.parametrize("loader", ["robot", "torch", "onnx"])
def test_bad_manifest_is_refused_naming_file_and_field(
    exported: Path, tmp_path: Path, case: str, loader: str
) -> None:
    folder = copy_of(exported, tmp_path)
    change, field = BAD[case]
    path = edit_manifest(folder, change)
    with pytest.raises(ManifestError, match=f"^{path}: field {field}"):
        Programs(folder) if loader == "robot" else RobotPrograms(path, loader)


def test_broken_json_names_the_file(exported: Path, tmp_path: Path) -> None:
    folder = copy_of(exported, tmp_path)
    path = folder / "manifest.json"
    path.write_text(path.read_text()[:-20])
    with pytest.raises(ManifestError, match=f"^{path}: not valid JSON"):
        RobotPrograms(folder, "onnx")
    with pytest.raises(ManifestError, match=f"^{path}: not valid JSON"):
        Programs(path)


def test_folder_or_manifest_both_load(exported: Path) -> None:
    a = RobotPrograms(exported, "onnx")
    b = RobotPrograms(exported / "manifest.json", "onnx")
    assert a.folder == b.folder and a.n_stages == b.n_stages

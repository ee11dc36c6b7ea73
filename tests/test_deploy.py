"""Per-robot programs (torch.export and ONNX) and per-robot DG equal the batched planners."""

from __future__ import annotations

import functools
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from torch_geometric.nn import GATConv

from d2coplan.deploy import (
    RobotPrograms,
    dg_message_bytes,
    export_planner,
    robot_inputs,
    robot_stages,
    run_scenes,
    run_team,
    team_dg,
)
from d2coplan.deploy.programs import ExportError
from d2coplan.export import export, typed
from d2coplan.hydra_config import compose
from d2coplan.nn import D2CoPlan, PairOverlaps, save_checkpoint
from d2coplan.planners import DecentralizedGreedy
from d2coplan.planners.learned import LearnedPlanner
from d2coplan.world import Scenes, WorldConfig, adjacency, sample_scenes

pytestmark = pytest.mark.usefixtures("one_thread")

TINY = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=12.0)
PAPER = WorldConfig()
#: crop features 18 -> 16 (Horner: F_out <= F_in) -> 24 (taps: F_out > F_in): both splits
TINY_KW = {"grid": 40, "step": 8, "sensing_range": 3, "encoder": "crop", "gnn_features": (16, 24)}


def onnx_or_skip() -> str:
    pytest.importorskip("onnxruntime")
    pytest.importorskip("onnxscript")
    return "onnx"


BACKENDS = ["torch", "onnx"]


def untrained(seed: int, **kw) -> D2CoPlan:
    """An untrained network with random (non-zero) biases, so that logits have no exact ties."""
    torch.manual_seed(seed)
    model = D2CoPlan(**kw).eval()
    with torch.no_grad():
        for name, p in model.named_parameters():
            if name.endswith("bias"):
                p.normal_(0.0, 0.1)
    return model


def scene_set(config: WorldConfig, seed: int) -> Scenes:
    """Random scenes of several team sizes plus hand-made ones: corners, borders, isolated robots,
    a shared cell and a single robot, all on the same kind of target maps."""
    g = config.grid - 1
    mid = config.grid // 2
    hand = [
        [[0, 0], [0, g], [g, 0], [g, g], [0, mid], [mid, 0], [mid, mid], [mid + 1, mid + 1]],
        [[mid, mid], [mid, mid], [mid, mid + 3], [g, mid], [g, mid + 2], [0, 1], [1, 0], [g, g]],
    ]
    out = []
    for k, robots in enumerate(hand):
        t = sample_scenes(config, 1, 1, torch.Generator().manual_seed(seed + k)).targets
        out.append(Scenes(targets=t, robots=torch.tensor([robots]), batch_size=[1]))
    for n, count in ((1, 2), (3, 3), (8, 4), (15, 4)):
        out.append(sample_scenes(config, count, n, torch.Generator().manual_seed(seed + 10 * n)))
    return out


def check_cases(config: WorldConfig, scenes: list[Scenes]) -> None:
    """The scene set really holds isolated robots and robots on the border."""
    isolated = sum(int((adjacency(config, s.robots).sum(-1) == 0).sum()) for s in scenes)
    border = sum(
        int(((s.robots == 0) | (s.robots == config.grid - 1)).any(-1).sum()) for s in scenes
    )
    assert isolated >= 5 and border >= 10


def assert_same_as_batched(
    programs: RobotPrograms, model: D2CoPlan, config: WorldConfig, scenes: list[Scenes]
) -> None:
    planner = LearnedPlanner(model, config)
    for s in scenes:
        acts, logits = run_scenes(programs, config, s)
        ref_logits = planner.logits(s)
        assert torch.equal(acts, planner(s)), (acts, planner(s))
        assert torch.allclose(logits, ref_logits, atol=1e-4, rtol=1e-4)


@pytest.fixture(scope="module", params=[1, 2], ids=["K1", "K2"])
def tiny_export(request, tmp_path_factory) -> tuple[D2CoPlan, Path]:
    k = request.param
    model = untrained(k, **TINY_KW, k_hops=k)
    formats = ["torch"]
    try:
        import onnxruntime  # noqa: F401
        import onnxscript  # noqa: F401

        formats.append("onnx")
    except ImportError:
        pass
    out = tmp_path_factory.mktemp(f"tiny_k{k}")
    export_planner(model, out, max_neighbours=8, formats=formats)
    return model, out


@pytest.mark.parametrize("backend", BACKENDS)
def test_programs_equal_batched_planner(tiny_export, backend: str) -> None:
    model, out = tiny_export
    if backend == "onnx":
        onnx_or_skip()
    scenes = scene_set(TINY, seed=100 + model.k_hops)
    check_cases(TINY, scenes)
    programs = RobotPrograms(out, backend)
    assert programs.n_stages == 1 + 2 * model.k_hops  # rounds = layers x K
    assert_same_as_batched(programs, model, TINY, scenes)


@pytest.mark.parametrize("backend", BACKENDS)
def test_padding_rows_are_ignored(tiny_export, backend: str) -> None:
    model, out = tiny_export
    if backend == "onnx":
        onnx_or_skip()
    programs = RobotPrograms(out, backend)
    rng = np.random.default_rng(0)
    for stage in range(1, programs.n_stages):
        spec = programs.stages[stage]["inputs"]
        state = rng.normal(size=spec[0]["shape"]).astype(np.float32)
        msgs = rng.normal(size=spec[1]["shape"]).astype(np.float32)
        s_row = rng.uniform(0.1, 1.0, size=spec[2]["shape"]).astype(np.float32)
        mask = np.zeros(spec[3]["shape"], dtype=bool)
        mask[:3] = True
        junk_msgs, junk_row = msgs.copy(), s_row.copy()
        junk_msgs[3:] = np.nan
        junk_row[3:] = 7.0
        a = programs.run(stage, state, msgs * mask[:, None], s_row * mask, mask)
        b = programs.run(stage, state, junk_msgs, junk_row, mask)
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def test_message_bytes(tiny_export) -> None:
    model, out = tiny_export
    programs = RobotPrograms(out, "torch")
    manifest = json.loads((out / "manifest.json").read_text())
    k = model.k_hops
    # layer 0 (18 -> 16, Horner) sends 16 floats per round, layer 1 (16 -> 24, taps) 16
    assert manifest["message_floats"] == [16] * k + [16] * k
    assert manifest["message_bytes_per_decision"] == 4 * 32 * k
    s = sample_scenes(TINY, 1, 10, torch.Generator().manual_seed(5))
    res = run_team(programs, *robot_inputs(TINY, s))
    deg = adjacency(TINY, s.robots)[0].sum(-1).numpy()
    assert (res.bytes_sent == 4 * 32 * k).all()
    assert np.array_equal(res.bytes_received, deg * 4 * 32 * k)
    assert res.rounds == 2 * k
    # the order robots run in within a round changes nothing (rounds are synchronous)
    rev = run_team(programs, *robot_inputs(TINY, s), order=list(range(9, -1, -1)))
    assert np.array_equal(rev.actions, res.actions) and np.array_equal(rev.logits, res.logits)
    with pytest.raises(ValueError, match="permutation"):
        run_team(programs, *robot_inputs(TINY, s), order=[0] * 10)


def test_full_map_encoder_programs(tmp_path: Path) -> None:
    model = untrained(3, **{**TINY_KW, "encoder": "full"}, k_hops=1)
    export_planner(model, tmp_path, max_neighbours=8, formats=["torch"])
    scenes = scene_set(TINY, seed=7)
    assert_same_as_batched(RobotPrograms(tmp_path, "torch"), model, TINY, scenes)


@pytest.mark.slow
@pytest.mark.parametrize("k", [1, 2])
def test_paper_default_architecture_both_formats(tmp_path: Path, k: int) -> None:
    """The default planner (crop encoder, gnn [512, 128]) on the paper world, N up to 50."""
    model = untrained(10 + k, grid=100, encoder="crop", k_hops=k)
    formats = ["torch"]
    try:
        import onnxruntime  # noqa: F401
        import onnxscript  # noqa: F401

        formats.append("onnx")
    except ImportError:
        pass
    export_planner(model, tmp_path, formats=formats)
    scenes = scene_set(PAPER, seed=20 + k)[:3]
    scenes.append(sample_scenes(PAPER, 2, 50, torch.Generator().manual_seed(k)))
    check_cases(PAPER, scenes[:2])
    for backend in formats:
        assert_same_as_batched(RobotPrograms(tmp_path, backend), model, PAPER, scenes)
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    # layer 0 258 -> 512 (taps: sends its 258 inputs), layer 1 512 -> 128 (Horner: sends 128)
    assert manifest["message_bytes_per_decision"] == 4 * k * (258 + 128)


def package_env() -> dict[str, str]:
    """The environment of a subprocess that imports this d2coplan (the tested source tree)."""
    import os

    import d2coplan

    src = str(Path(d2coplan.__file__).resolve().parents[1])
    return {**os.environ, "PYTHONPATH": os.pathsep.join([src, os.environ.get("PYTHONPATH", "")])}


def _export(overrides: list[str]) -> Path:
    return export(typed(compose(overrides, config_name="export")))


def export_cli(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    """``python -m d2coplan.export ARGS`` as a user types it, in ``cwd``."""
    return subprocess.run(
        [sys.executable, "-m", "d2coplan.export", *args],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=cwd,
        env=package_env(),
    )


def test_export_cli(tmp_path: Path) -> None:
    model = untrained(4, **TINY_KW, k_hops=1)
    ck = save_checkpoint(tmp_path / "planner.pt", model, {"world": TINY.to_dict()})
    manifest = _export([f"planner.checkpoint={ck}", "formats=[torch]", "max_neighbours=6"])
    assert manifest == tmp_path / "robot_programs" / "manifest.json"
    meta = json.loads(manifest.read_text())
    assert meta["max_neighbours"] == 6 and meta["extra"]["world"] == TINY.to_dict()
    assert len(meta["extra"]["checkpoint_sha256"]) == 64
    assert [s["name"] for s in meta["stages"]] == ["encode", "hop1", "hop2"]
    planner = LearnedPlanner.from_checkpoint(ck)
    s = sample_scenes(TINY, 4, 6, torch.Generator().manual_seed(9))
    acts, _ = run_scenes(RobotPrograms(manifest, "torch", checkpoint=ck), TINY, s)
    assert torch.equal(acts, planner(s))
    other = save_checkpoint(tmp_path / "other.pt", untrained(5, **TINY_KW), {})
    with pytest.raises(ValueError, match="not the checkpoint"):
        RobotPrograms(manifest.parent, "torch", checkpoint=other)


def test_export_cli_rejects_bad_arguments(tmp_path: Path) -> None:
    ck = save_checkpoint(tmp_path / "planner.pt", untrained(4, **TINY_KW), {})
    with pytest.raises(
        ValueError, match=r"max_neighbours=100000000 is out of range; allowed: 1\.\.4096"
    ):
        _export([f"planner.checkpoint={ck}", "max_neighbours=100000000"])
    with pytest.raises(ValueError, match="max_neighbours=0 is out of range"):
        _export([f"planner.checkpoint={ck}", "max_neighbours=0"])
    (tmp_path / "a_file").write_text("x")
    with pytest.raises(ValueError, match="out=.*a_file is a file; allowed: a folder"):
        _export([f"planner.checkpoint={ck}", f"out={tmp_path / 'a_file'}"])
    with pytest.raises(ValueError, match="formats"):
        _export([f"planner.checkpoint={ck}", "formats=[tflite]"])
    with pytest.raises(FileNotFoundError, match="planner.checkpoint"):
        _export([f"planner.checkpoint={tmp_path / 'missing.pt'}"])
    with pytest.raises(ValueError, match="formats"):
        export_planner(untrained(0, **TINY_KW), tmp_path, formats=["tflite"])


@pytest.mark.parametrize(
    ("override", "needle"),
    [
        ("max_neighbours=100000000", "max_neighbours=100000000 is out of range; allowed: 1..4096"),
        ("out=FILE", "is a file; allowed: a folder"),
        ("layer=GraphConv", "cannot be exported per robot"),
    ],
)
def test_export_command_fails_in_one_line(tmp_path: Path, override: str, needle: str) -> None:
    """The real command: a refused value or part is one line on stderr, no traceback, status 2."""
    kw = (
        {**TINY_KW, "layer": "torch_geometric.nn.GraphConv"}
        if override.startswith("layer")
        else TINY_KW
    )
    ck = save_checkpoint(tmp_path / "planner.pt", untrained(4, **kw), {})
    (tmp_path / "FILE").write_text("x")
    args = [f"planner.checkpoint={ck}", "formats=[torch]"]
    if not override.startswith("layer"):
        args.append(override.replace("FILE", str(tmp_path / "FILE")))
    out = export_cli(args, tmp_path)
    assert out.returncode == 2, out.stderr[-2000:]
    lines = [line for line in out.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and needle in lines[0], out.stderr[-2000:]
    assert "Traceback" not in out.stderr
    assert not (tmp_path / "export.log").exists()


def test_tampered_program_is_refused(tmp_path: Path) -> None:
    export_planner(untrained(6, **TINY_KW), tmp_path, formats=["torch"])
    RobotPrograms(tmp_path, "torch")
    with pytest.raises(ValueError, match="onnx"):
        RobotPrograms(tmp_path, "onnx")
    f = tmp_path / "torch" / "hop1.pt2"
    data = bytearray(f.read_bytes())
    data[len(data) // 2] ^= 1
    f.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="SHA-256"):
        RobotPrograms(tmp_path, "torch")


def test_unknown_layers_are_refused_in_one_line() -> None:
    model = D2CoPlan(**TINY_KW, layer="torch_geometric.nn.GraphConv")
    with pytest.raises(ExportError, match=r"layer 0 \(GraphConv\) cannot be exported per robot"):
        robot_stages(model)


def test_too_many_neighbours_is_a_clear_error(tmp_path: Path) -> None:
    model = untrained(5, **TINY_KW)
    export_planner(model, tmp_path, max_neighbours=1, formats=["torch"])
    robots = torch.tensor([[[10, 10], [10, 12], [12, 10]]])
    t = sample_scenes(TINY, 1, 1, torch.Generator().manual_seed(0)).targets
    s = Scenes(targets=t, robots=robots, batch_size=[1])
    with pytest.raises(ValueError, match="max_neighbours=1"):
        run_scenes(RobotPrograms(tmp_path, "torch"), TINY, s)


@pytest.mark.parametrize("config", [TINY, PAPER], ids=["tiny", "paper"])
def test_robot_dg_equals_decentralized_greedy(config: WorldConfig) -> None:
    dg = DecentralizedGreedy(config)
    scenes = scene_set(config, seed=3)
    if config is PAPER:
        scenes.append(sample_scenes(config, 3, 50, torch.Generator().manual_seed(1)))
    check_cases(config, scenes[:2] if config is PAPER else scenes)
    for s in scenes:
        mine = torch.stack(
            [torch.from_numpy(team_dg(config, s[b : b + 1])[0]) for b in range(s.batch_size[0])]
        )
        assert torch.equal(mine, dg(s))
    assert dg_message_bytes(PAPER) == 352 + 6  # 53 x 53 bits, cell and id


@pytest.mark.slow
def test_decentralized_benchmark_runs(tmp_path: Path) -> None:
    """The benchmark script runs end to end (tiny settings) and checks its own actions."""
    onnx_or_skip()
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "decentralized.py"
    fig = tmp_path / "rt.png"
    out = subprocess.run(
        [sys.executable, str(script), "--ns", "4,6", "--scenes", "1", "--repeat", "1"]
        + ["--figure", str(fig)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.count("| 4 |") == 1 and "| 6 |" in out.stdout
    assert "sends 1080 B (measured: [1080] B) in 2 rounds" in out.stdout
    assert fig.stat().st_size > 10_000


def test_export_command_writes_programs(tmp_path: Path) -> None:
    """The real Hydra command, as a user types it, writes a folder that loads and is checksummed."""
    ck = save_checkpoint(
        tmp_path / "planner.pt", untrained(4, **TINY_KW), {"world": TINY.to_dict()}
    )
    args = [f"planner.checkpoint={ck}", "out=progs", "max_neighbours=5", "formats=[torch]"]
    out = export_cli(args, tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    assert f"wrote {tmp_path / 'progs' / 'manifest.json'}" in out.stdout
    programs = RobotPrograms(tmp_path / "progs", "torch", checkpoint=ck)
    assert programs.max_neighbours == 5 and programs.manifest["extra"]["world"] == TINY.to_dict()
    assert (tmp_path / "progs" / "robot.py").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["planner.pt", "progs"]  # nothing else


def gat_with_edges(seed: int, **gat) -> D2CoPlan:
    """Crop features 18 -> 16 -> 12 through GATConv(edge_dim=28) on the pair overlaps."""
    layer = functools.partial(GATConv, edge_dim=28, heads=2, concat=False, **gat)
    kw = {**TINY_KW, "gnn_features": (16, 12), "comm_range": TINY.comm_range}
    model = untrained(seed, **kw, layer=layer, edges=functools.partial(PairOverlaps))
    with torch.no_grad():  # attention that the edge term moves well beyond float noise
        for g in model.gnn:
            g.att_edge.normal_(0.0, 3.0)
    return model


#: a cluster where every robot has 3 or 4 neighbours, and one isolated robot (self-loop fill of
#: no incoming edges); a second scene of random robots
GAT_ROBOTS = [[10, 10], [10, 16], [16, 10], [16, 16], [13, 13], [13, 19], [35, 35]]


@pytest.mark.parametrize("fill", ["mean", "max", 0.5])
def test_gat_with_edge_features_equals_batched(tmp_path: Path, fill) -> None:
    model = gat_with_edges(21, fill_value=fill)
    assert all(g.lin_edge is not None for g in model.gnn)
    formats = ["torch", "onnx"] if fill == "mean" else ["torch"]
    if fill == "mean":
        onnx_or_skip()
    export_planner(model, tmp_path, max_neighbours=8, formats=formats)
    t = sample_scenes(TINY, 1, 1, torch.Generator().manual_seed(4)).targets
    scenes = [
        Scenes(targets=t, robots=torch.tensor([GAT_ROBOTS]), batch_size=[1]),
        sample_scenes(TINY, 2, 9, torch.Generator().manual_seed(8)),
    ]
    deg = adjacency(TINY, scenes[0].robots)[0].sum(-1)
    assert deg[:-1].min() >= 3 and deg[-1] == 0
    for backend in formats:
        assert_same_as_batched(RobotPrograms(tmp_path, backend), model, TINY, scenes)
    # the edge term is in the logits: without it the batched planner gives other logits
    ref = LearnedPlanner(model, TINY).logits(scenes[0])
    with torch.no_grad():
        for g in model.gnn:
            g.att_edge.zero_()
    assert not torch.allclose(LearnedPlanner(model, TINY).logits(scenes[0]), ref, atol=1e-3)
    # each layer sends x W (2 heads), a_src (2) and the sender's cell (2): the receiver computes
    # each round's edge features from the cells that arrived in it (a lost message loses a round)
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["message_floats"] == [2 * 16 + 2 + 2, 2 * 12 + 2 + 2]
    assert manifest["message_bytes_per_decision"] == 4 * (36 + 28)


def test_gat_refusals_name_the_option() -> None:
    with pytest.raises(ExportError, match=r"layer 0 \(GATConv\): GATConv\(residual=True\)"):
        robot_stages(gat_with_edges(1, residual=True))
    with pytest.raises(ExportError, match=r"GATConv\(fill_value='mul'\) is not exported"):
        robot_stages(gat_with_edges(1, fill_value="mul"))


def test_exporting_the_shipped_planner_writes_into_the_launch_directory(tmp_path: Path) -> None:
    """``planner.checkpoint=pretrained`` without ``out``: ./robot_programs, the package untouched."""
    import d2coplan

    weights = Path(d2coplan.__file__).parent / "weights"
    before = sorted(p.name for p in weights.iterdir())
    out = export_cli(["planner.checkpoint=pretrained", "formats=[onnx]"], tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    assert f"wrote {tmp_path / 'robot_programs' / 'manifest.json'}" in out.stdout
    assert sorted(p.name for p in weights.iterdir()) == before

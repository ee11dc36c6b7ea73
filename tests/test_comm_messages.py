"""Smaller messages at export (issue 23): float16 and int8 with a per-message scale."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from d2coplan.deploy import RobotPrograms, dg_message_bytes, export_planner, run_team
from d2coplan.deploy.robot import payload_bytes, transmit
from d2coplan.envs import CoverageEnv
from d2coplan.world import CommConfig, WorldConfig
from test_comm import SMALL, model_of

pytestmark = pytest.mark.usefixtures("one_thread")

DTYPES = ("float32", "float16", "int8")


@pytest.fixture(scope="module")
def folders(tmp_path_factory) -> dict[str, Path]:
    model = model_of("greedy", seed=5)
    out = {}
    for dtype in DTYPES:
        out[dtype] = tmp_path_factory.mktemp(dtype)
        export_planner(model, out[dtype], max_neighbours=16, formats=["torch"], message_dtype=dtype)
    return out


def test_transmit_rounds_within_one_step_and_keeps_the_cell() -> None:
    rng = np.random.default_rng(0)
    m = np.concatenate([rng.normal(0, 3, (1, 40)), [[37.0, 5.0]]], axis=1).astype(np.float32)
    body = m[:, :-2]
    bounds = {"float16": np.abs(body) * 2.0**-11, "int8": np.abs(body).max() / 127 / 2 + 1e-6}
    for dtype, bound in bounds.items():
        got = transmit(m, True, dtype)
        assert got.dtype == np.float32 and got.shape == m.shape
        assert np.array_equal(got[:, -2:], m[:, -2:])  # the cell travels exactly (int16)
        assert (np.abs(got[:, :-2] - body) <= bound).all(), dtype  # half a step at most
        assert not np.array_equal(got[:, :-2], body)  # it is really rounded
    if_int8 = transmit(m, True, "int8")[:, :-2] / (np.abs(m[:, :-2]).max() / 127)
    assert np.allclose(if_int8, np.rint(if_int8), atol=1e-3)  # 255 levels of one scale
    assert np.array_equal(transmit(np.zeros((1, 4), np.float32), False, "int8"), np.zeros((1, 4)))
    assert np.array_equal(transmit(m, True, "float32"), m)
    with pytest.raises(ValueError, match="message_dtype='bf16' is unknown"):
        transmit(m, True, "bf16")


def test_bytes_per_decision_in_the_manifest(folders) -> None:
    env = CoverageEnv(num_envs=1, n_robots=12, world=SMALL, seed=3, comm=CommConfig(0.0, 2, 0))
    td = env.reset()
    win = td["agents", "window"][0][:, None].float().numpy()
    pos, shift = td["agents", "position"][0].numpy(), td["agents", "graph_shift"][0].numpy()
    for dtype, folder in folders.items():
        m = json.loads((folder / "manifest.json").read_text())
        assert m["message_dtype"] == dtype
        rounds = [s for s in m["stages"] if not s["final"]]
        widths = [s["outputs"][1]["shape"][1] for s in rounds]
        cells = [s["cell"] for s in rounds]
        assert cells == [True, True]  # GreedyConv sends the sender's cell every round
        per = {"float32": [4 * w for w in widths], "float16": [2 * w for w in widths]}
        per["int8"] = [(w - 2) + 4 + 2 * 2 for w in widths]
        assert m["message_bytes_per_decision"] == sum(per[dtype])
        assert m["message_bytes_per_decision_with_ids"] == sum(per[dtype]) + 2 * len(widths)
        res = run_team(RobotPrograms(folder, "torch"), win, pos, shift)
        assert (res.bytes_sent == sum(per[dtype])).all()
        deg = (shift > 0).sum(1)
        assert np.array_equal(res.bytes_received, deg * sum(per[dtype]))
    assert payload_bytes(10, False, "int8") == 14 and payload_bytes(10, True, "float16") == 20
    assert dg_message_bytes(WorldConfig()) == 358


def test_small_messages_keep_the_actions_of_float32(folders) -> None:
    env = CoverageEnv(num_envs=8, n_robots=20, world=SMALL, seed=9, comm=CommConfig(0.0, 2, 0))
    td = env.reset()
    progs = {d: RobotPrograms(f, "torch") for d, f in folders.items()}
    same = {"float16": 0, "int8": 0}
    worst = {"float16": 0.0, "int8": 0.0}
    total = 0
    for b in range(env.num_envs):
        args = (
            td["agents", "window"][b][:, None].float().numpy(),
            td["agents", "position"][b].numpy(),
            td["agents", "graph_shift"][b].numpy(),
        )
        ref = run_team(progs["float32"], *args)
        total += ref.actions.size
        for dtype in same:
            got = run_team(progs[dtype], *args)
            same[dtype] += int((got.actions == ref.actions).sum())
            err = np.abs(got.logits - ref.logits) / np.maximum(np.abs(ref.logits), 1.0)
            worst[dtype] = max(worst[dtype], float(err.max()))
            # a manifest's dtype is only a default: the same programs run any dtype
            over = run_team(progs["float32"], *args, message_dtype=dtype)
            assert np.array_equal(over.logits, got.logits)
    assert worst["float16"] > 0 and worst["int8"] > worst["float16"]  # messages really rounded
    assert worst["float16"] <= 1e-2 and worst["int8"] <= 5e-2, worst
    assert same["float16"] >= 0.99 * total and same["int8"] >= 0.95 * total, (same, total)

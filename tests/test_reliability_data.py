"""Reliability of dataset generation and file writes: bad arguments, bad cache folders, Ctrl-C,
orphan temp files and file permissions."""

from __future__ import annotations

import _thread
import json
import os
import re
import signal
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import torch

import d2coplan.data.dataset as dataset_mod
import d2coplan.data.moving as moving_mod
from d2coplan.data import load_or_generate, load_or_generate_moving
from d2coplan.data.cache import CacheDirError, check_sizes, generate_chunks, parts_dir_of
from d2coplan.files import ORPHAN_AGE_S, atomic_save, atomic_write_json, atomic_write_text
from d2coplan.world import WorldConfig

CFG = WorldConfig(grid=40, sensing_range=3, step=8, comm_range=10.0)

pytestmark = pytest.mark.usefixtures("one_thread")


# --- arguments: refused with key, value and range, before any work ------------------------------


@pytest.mark.parametrize(
    ("override", "pattern"),
    [
        ("n_scenes=abc", r"n_scenes='abc' must be an integer; allowed: >= 1"),
        ("n_scenes=2.5", r"n_scenes=2\.5 must be an integer; allowed: >= 1"),
    ],
)
def test_data_command_refuses_bad_values_naming_key_and_range(
    tmp_path: Path, override: str, pattern: str
) -> None:
    cache = tmp_path / "cache"
    cmd = [
        sys.executable, "-m", "d2coplan.data", override, "n_robots=3",
        f"cache_dir={cache}", f"hydra.run.dir={tmp_path / 'run'}",
        "world.grid=40", "world.sensing_range=3", "world.step=8",
    ]  # fmt: skip
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert out.returncode != 0
    assert re.search(pattern, out.stderr + out.stdout), out.stderr[-2000:]
    assert not cache.exists()  # refused before any work: not even the cache folder was made


@pytest.mark.parametrize(
    ("kwargs", "error", "pattern"),
    [
        ({"n_scenes": 2.5}, TypeError, r"n_scenes=2\.5 must be an integer; allowed: >= 1"),
        ({"n_scenes": "10"}, TypeError, r"n_scenes='10' must be an integer"),
        ({"n_robots": True}, TypeError, r"n_robots=True must be an integer; allowed: >= 1"),
        ({"n_robots": 0}, ValueError, r"n_robots=0 is out of range; allowed: >= 1"),
        ({"seed": 1.0}, TypeError, r"seed=1\.0 must be an integer; allowed: \[-\d+, \d+\]"),
        ({"seed": 2**62}, ValueError, r"seed=\d+ is out of range; allowed: \[-\d+, \d+\]"),
        ({"chunk": "8"}, TypeError, r"chunk='8' must be an integer; allowed: >= 1"),
        ({"chunk": 0}, ValueError, r"chunk=0 is out of range; allowed: >= 1"),
    ],
)
def test_load_or_generate_refuses_bad_sizes_before_any_work(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, kwargs: dict, error: type, pattern: str
) -> None:
    called = []
    monkeypatch.setattr(dataset_mod, "generate", lambda *a, **k: called.append(1))
    args = {"n_scenes": 10, "n_robots": 3, "seed": 0, "chunk": 4, **kwargs}
    with pytest.raises(error, match=pattern):
        load_or_generate(CFG, cache_dir=tmp_path / "c", progress=False, **args)
    with pytest.raises(error, match=pattern):
        load_or_generate_moving(CFG, cache_dir=tmp_path / "c", progress=False, **args)
    assert not called and not (tmp_path / "c").exists()
    check_sizes(10, 3, -5, 1)  # negative seeds work with torch and stay allowed


# --- the cache folder: checked before generating -------------------------------------------------


def _bad_dirs(tmp_path: Path) -> dict[str, Path]:
    a_file = tmp_path / "a_file"
    a_file.write_text("not a folder")
    return {"is a file": a_file, "under a file": a_file / "sub"}


@pytest.mark.parametrize("case", ["is a file", "under a file"])
def test_cache_dir_that_cannot_hold_files_is_refused_before_generating(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, case: str
) -> None:
    called = []
    real = dataset_mod.generate
    monkeypatch.setattr(dataset_mod, "generate", lambda *a, **k: called.append(1) or real(*a, **k))
    bad = _bad_dirs(tmp_path)[case]
    pattern = "is a file, not a folder" if case == "is a file" else "is not writable"
    with pytest.raises(CacheDirError, match=rf"cache_dir={bad} {pattern}"):
        load_or_generate(CFG, 10, 3, seed=0, cache_dir=bad, chunk=4, progress=False)
    assert called == []


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_cache_dir_is_refused_before_generating(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    monkeypatch.setattr(dataset_mod, "generate", lambda *a, **k: pytest.fail("generated"))
    try:
        with pytest.raises(CacheDirError, match="is not writable"):
            load_or_generate(CFG, 10, 3, cache_dir=ro, progress=False)
    finally:
        ro.chmod(0o755)


def test_cache_entry_that_is_a_folder_is_refused_before_generating(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    _, path, _ = load_or_generate(CFG, 10, 3, seed=0, cache_dir=tmp_path / "a", progress=False)
    (tmp_path / "b" / path.name).mkdir(parents=True)
    monkeypatch.setattr(dataset_mod, "generate", lambda *a, **k: pytest.fail("generated"))
    with pytest.raises(CacheDirError, match="is not a file"):
        load_or_generate(CFG, 10, 3, seed=0, cache_dir=tmp_path / "b", progress=False)


# --- Ctrl-C during generation: stops at once, keeps finished chunks, resumes --------------------


@pytest.fixture()
def sigint_raises():
    """Python's own Ctrl-C handler for SIGINT, whatever the launcher left (a shell starts background
    jobs with SIGINT ignored, and then ``_thread.interrupt_main`` does nothing)."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


@pytest.mark.usefixtures("sigint_raises")
def test_ctrl_c_stops_generation_within_a_second() -> None:
    interrupted_at: list[float] = []
    lock = threading.Lock()

    def slow(m: int, g: torch.Generator) -> tuple[torch.Tensor]:
        time.sleep(0.3)
        with lock:
            if not interrupted_at:  # Ctrl-C as the first chunk finishes
                interrupted_at.append(time.perf_counter())
                _thread.interrupt_main()
        return (torch.zeros(m),)

    with pytest.raises(KeyboardInterrupt):
        generate_chunks(40, 1, 0, slow, "test", progress=False, workers=2)
    stopped = time.perf_counter() - interrupted_at[0]
    # today's code waited for all 40 chunks (about 6 s); now only the running one finishes
    assert stopped < 1.5, f"took {stopped:.1f} s to stop"


@pytest.mark.usefixtures("sigint_raises")
@pytest.mark.parametrize("kind", ["static", "moving"])
def test_ctrl_c_keeps_finished_chunks_and_the_next_run_resumes_to_the_same_bytes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, kind: str
) -> None:
    mod, name = (
        (dataset_mod, "sample_scenes") if kind == "static" else (moving_mod, "sample_episodes")
    )
    load = load_or_generate if kind == "static" else load_or_generate_moving
    args = (CFG, 60, 4)
    kw = {"seed": 5, "chunk": 5, "progress": False}
    _, clean, _ = load(*args, cache_dir=tmp_path / "clean", **kw)

    real = getattr(mod, name)
    calls: list[int] = []

    def interrupting(*a, **k):
        calls.append(1)
        if len(calls) == 4:
            _thread.interrupt_main()
            time.sleep(0.2)
        return real(*a, **k)

    monkeypatch.setattr(mod, name, interrupting)
    with pytest.raises(KeyboardInterrupt):
        load(*args, cache_dir=tmp_path / "run", **kw)
    final = tmp_path / "run" / clean.name
    parts = parts_dir_of(final)
    kept = sorted(parts.glob("chunk-*.pt"))
    assert not final.exists() and 3 <= len(kept) < 12
    calls.clear()
    monkeypatch.setattr(mod, name, lambda *a, **k: calls.append(1) or real(*a, **k))
    _, path, hit = load(*args, cache_dir=tmp_path / "run", **kw)
    assert not hit and path == final
    assert len(calls) == 12 - len(kept)  # only the missing chunks were made again
    assert path.read_bytes() == clean.read_bytes()
    assert not parts.exists()


def test_a_failing_chunk_keeps_the_others(tmp_path: Path) -> None:
    def make(m: int, g: torch.Generator) -> tuple[torch.Tensor]:
        x = torch.rand(m, generator=g)
        if float(x[0]) < 0.25:  # a fixed subset of the seeded chunks fails
            raise RuntimeError("boom")
        return (x,)

    parts = tmp_path / "p.parts"
    with pytest.raises(RuntimeError, match="boom"):
        generate_chunks(30, 1, 0, make, "t", progress=False, workers=1, parts_dir=parts)
    assert len(list(parts.glob("chunk-*.pt"))) >= 1


# --- files: orphan temp files, umask ------------------------------------------------------------


def test_orphan_temp_files_of_interrupted_writes_are_removed(tmp_path: Path) -> None:
    old = tmp_path / ".planner.pt.0a1b2c3d4e5f.d2coplan-tmp"  # a killed write of ours
    fresh = tmp_path / ".other.pt.abcdef012345.d2coplan-tmp"  # a write that may still be running
    mine = tmp_path / ".notes.tmp"  # not ours: never touched
    for f in (old, fresh, mine):
        f.write_bytes(b"x")
    past = time.time() - ORPHAN_AGE_S - 60
    for f in (old, mine):
        os.utime(f, (past, past))
    atomic_save({"a": 1}, tmp_path / "x.pt")
    assert not old.exists()
    assert fresh.exists() and mine.exists()
    assert torch.load(tmp_path / "x.pt", weights_only=True) == {"a": 1}


def test_orphan_clean_up_never_deletes_a_strangers_temp_files(tmp_path: Path) -> None:
    """issue 24: ``.backup.20261216.tmp`` and ``.notes.md.draft_v2.tmp`` were lost in a trial."""
    strangers = [
        ".backup.20261216.tmp",
        ".notes.md.draft_v2.tmp",
        ".planner.pt.k2j4h5g6.tmp",  # a tempfile.mkstemp name: could be anyone's
        ".metrics.json.0a1b2c3d4e5f.tmp",
        ".x.0a1b2c3d4e5f.d2coplan-tmp.bak",
    ]
    past = time.time() - ORPHAN_AGE_S - 3600
    for name in strangers:
        (tmp_path / name).write_bytes(b"precious")
        os.utime(tmp_path / name, (past, past))
    atomic_save({"a": 1}, tmp_path / "x.pt")
    atomic_write_json({"a": 1}, tmp_path / "m.json")
    _, ds, _ = load_or_generate(CFG, 6, 3, seed=0, cache_dir=tmp_path, progress=False)
    for name in strangers:
        assert (tmp_path / name).read_bytes() == b"precious", name
    assert not list(tmp_path.glob("*.d2coplan-tmp"))


@pytest.mark.parametrize("umask", [0o022, 0o002, 0o077])
def test_outputs_are_written_with_the_users_umask(tmp_path: Path, umask: int) -> None:
    before = os.umask(umask)
    try:
        atomic_save({"a": 1}, tmp_path / "a.pt")
        atomic_write_text("hi\n", tmp_path / "a.txt")
        atomic_write_json({"b": 2.0}, tmp_path / "a.json")
        _, ds, _ = load_or_generate(CFG, 6, 3, seed=0, cache_dir=tmp_path, progress=False)
    finally:
        os.umask(before)
    for f in ("a.pt", "a.txt", "a.json", ds.name):
        assert stat.S_IMODE((tmp_path / f).stat().st_mode) == 0o666 & ~umask, f
    assert json.loads((tmp_path / "a.json").read_text()) == {"b": 2.0}
    assert (tmp_path / "a.txt").read_text() == "hi\n"

"""Every fenced shell command of README.md and docs/*.md runs, and ``metrics.json`` holds exactly
the keys that docs/guide.md lists.

Each page's commands run in order in a folder of their own (so a page's ``outputs/run1`` is the one
its own earlier command wrote), as a newcomer would type them, at a tiny scale: size keys (world,
scenes, robots, epochs, iterations, episodes) are appended to every ``python -m d2coplan.<entry>``
command and win over the page's values, while the page's choices (encoder, layer, loss, mapper,
regime, checkpoint) stay. Commands that need a GPU or a cluster, or take long at any scale (the
report, Tables I/II, Fig. 6/7, an Optuna study), are composed with ``--cfg job`` instead: their
config must compose, with every key and type checked. ``make`` targets are checked to exist (and,
but for ``train``, to be run by ``.ci/run``), install commands to be the Makefile's own.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import runpy
import shlex
import subprocess
import sys
import traceback
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from hydra.core.global_hydra import GlobalHydra

from conftest import TINY_WORLD
from d2coplan.experiments.report.render import portable
from d2coplan.paths import run_notes
from d2coplan.training.loggers import make_logger

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
SHELL = {"bash", "sh", "shell", "console"}
ENTRIES = {"train", "evaluate", "data", "rl", "export"}

#: size keys per entry point (the page's own value is replaced); world keys are left out where the
#: page names the shipped planner (``pretrained``), which is trained on the paper's world
TINY_TRAIN = [
    "data.n_scenes=30",
    "data.n_robots=6",
    "data.fresh_per_epoch=12",
    "train.epochs=1",
    "train.batch_size=8",
    "train.progress=false",
    "train.threads=1",
    "train.closed_loop_episodes=2",
    "train.closed_loop_steps=2",
    "planner.gnn.features=[16,8]",
]
TINY_REGIME = ["regime.data.n_scenes=10", "regime.data.n_robots=4"]
TINY_STAGES = {  # each regime's keys: its stages, and eval_batch_size for the shipped ones
    "separate": ["pretrain", "map_train", "eval_batch_size"],
    "frozen": ["pretrain", "action_train", "eval_batch_size"],
    "joint": ["action_train", "eval_batch_size"],
    "map_then_action": ["pretrain", "map_train", "action_train"],  # examples/custom_regime
}
TINY_EVALUATE = {
    "scaling": ["evaluate.n_robots=[4,6]", "evaluate.trials=2", "evaluate.timing_trials=1"],
    "rollout": [
        "evaluate.num_envs=2",
        "evaluate.n_robots=4",
        "evaluate.steps=3",
        "evaluate.snapshots=[0,2]",
    ],
    "closed_loop": [
        "evaluate.episodes=2",
        "evaluate.n_robots=[4]",
        "evaluate.steps=[3]",
        "evaluate.settings=[]",
        "evaluate.n_boot=50",
    ],
}
TINY_RL = [
    "n_robots=3",
    "max_steps=3",
    "collector.num_envs=2",
    "collector.iterations=2",
    "ppo.epochs=1",
    "ppo.minibatch=3",
    "ppo.critic_warmup=1",
    "eval_episodes=2",
    "eval_every=0",
    "threads=1",
    "progress=false",
]
TINY_DATA = ["n_scenes=20", "n_robots=4"]
#: a page that continues a run asks for more than the run did: one more than the tiny value
LONGER = {"train.epochs": 1, "collector.iterations": 2}
#: composed only: GPU or cluster, or long at any scale
COMPOSE_ONLY = (
    "hydra/launcher=slurm_gpu",
    "experiment=paper",
    "experiment=report",
    "experiment=generalization_robots",
    "experiment=generalization_density",
    "experiment=dmp",
    "hydra/sweeper=optuna_val",
)
PAGE_TIMEOUT_S = 600
PLACEHOLDER = "PLACEHOLDER"  # a page's <your value> (composed only: a run needs real values)


def fenced_commands(text: str) -> list[str]:
    """The commands of the shell-tagged fenced blocks of a Markdown page, continuation lines
    joined (comments are dropped later by ``shlex``)."""
    cmds, fence, buf = [], None, ""
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            fence = line.strip()[3:].strip() if fence is None else None
            continue
        if fence not in SHELL or not line.strip() or (not buf and line.lstrip().startswith("#")):
            continue
        buf += line.rstrip()
        if buf.endswith("\\"):
            buf = buf[:-1] + " "
            continue
        cmds.append(buf.strip())
        buf = ""
    return cmds


def _key(override: str) -> str:
    return override.split("=", 1)[0].lstrip("+~")


def _with_tiny(args: list[str], tiny: list[str]) -> list[str]:
    """``args`` then the tiny size keys; a continued run's own longer schedule stays longer."""
    own = {_key(a): a for a in args}
    out = list(args)
    for t in tiny:
        k, v = t.split("=", 1)
        if k in LONGER and k in own:
            out.append(f"{k}={int(v) + LONGER[k]}")
        else:
            out.append(t)
    return out


def _tiny(entry: str, args: list[str]) -> list[str]:
    """The size keys appended to ``python -m d2coplan.<entry> args``."""
    joined = " ".join(args)
    shipped = "checkpoint=pretrained" in joined
    world = [] if shipped else TINY_WORLD
    if entry == "data":
        return [*world, *TINY_DATA]
    if entry == "export":
        return []
    if entry == "rl":
        return [*world, *TINY_RL]
    over = [*world, *TINY_TRAIN]
    regime = next((a.split("=", 1)[1] for a in args if a.startswith("regime=")), None)
    if regime:
        over += TINY_REGIME
        for stage in TINY_STAGES[regime]:
            if stage == "eval_batch_size":
                over.append("regime.eval_batch_size=6")
            else:
                over += [f"regime.{stage}.epochs=1", f"regime.{stage}.batch_size=6"]
    if entry == "evaluate":
        kind = next((a.split("=", 1)[1] for a in args if a.startswith("experiment=")), "scaling")
        over += TINY_EVALUATE.get(kind, [])
    return over


def plan(command: str) -> tuple[str, list[str] | None, dict[str, str]]:
    """``(what, argv, env)`` for one documented command: ``run`` / ``compose`` with the argv to
    run, or ``checked`` (``argv`` None) for make targets and install steps checked statically."""
    tokens = shlex.split(re.sub(r"<[^<>]+>", PLACEHOLDER, command), comments=True)
    env: dict[str, str] = {}
    while tokens and re.fullmatch(r"[A-Z_][A-Z0-9_]*=.*", tokens[0]):
        k, v = tokens.pop(0).split("=", 1)
        env[k] = v
    parts = " ".join(tokens).split(" && ")
    if tokens[0] == "make":
        target = tokens[1]
        makefile = (ROOT / "Makefile").read_text()
        assert re.search(rf"^{re.escape(target)}:", makefile, re.M), f"no make target {target}"
        if target == "train":  # the Makefile's recipe is python -m d2coplan.train $(ARGS)
            assert "$(PY) -m d2coplan.train $(ARGS)" in makefile
            return "run", ["-m", "d2coplan.train", *_tiny("train", [])], env
        assert f"make {target}" in (ROOT / ".ci" / "run").read_text(), f"CI does not run {target}"
        return "checked", None, env
    if tokens[0] in ("pip", "python3", ".") or tokens[:3] == ["python", "-m", "pip"]:
        recipe = (ROOT / "Makefile").read_text()
        for part in parts:
            words = part.split()
            if words[0] == "pip":  # the same requirement as the Makefile installs
                assert words[-1].strip("\"'") in recipe, f"{part!r} is not what make installs"
            else:
                assert part in ("python3 -m venv .venv", ". .venv/bin/activate"), part
        return "checked", None, env
    torchrun = tokens[0] == "torchrun"
    if torchrun:
        tokens = ["python", *tokens[tokens.index("-m") :]]
    assert tokens[:2] == ["python", "-m"] and tokens[2].startswith("d2coplan."), command
    entry, args = tokens[2].split(".", 1)[1], tokens[3:]
    assert entry in ENTRIES, command
    compose = torchrun or any(c in args for c in COMPOSE_ONLY)
    if compose:
        args = [a.replace(PLACEHOLDER, "x") for a in args if a not in ("--multirun", "-m")]
        return "compose", ["-m", tokens[2], *args, "--cfg", "job"], env
    assert not any(PLACEHOLDER in a for a in args), (
        f"a placeholder in a command that runs: {command}"
    )
    return "run", ["-m", tokens[2], *_with_tiny(args, _tiny(entry, args))], env


def _untracked() -> set[str]:
    """Files under src/ and examples/ that git does not track (ignored ones too), but bytecode."""
    out = subprocess.run(
        ["git", "ls-files", "--others", "--", "src", "examples"],
        cwd=ROOT, capture_output=True, text=True, check=True,
    ).stdout.split()  # fmt: skip
    return {f for f in out if "__pycache__" not in f and not f.endswith(".pyc")}


def run_page(page: Path, folder: Path, cache: Path) -> list[tuple[str, str, int, str]]:
    """Every command of ``page`` in ``folder``: ``(command, what, returncode, output tail)``.

    The commands that run go, in order, to one worker process (:func:`serve`), which runs each
    through its entry point's ``__main__`` with the command's own argv: one import of torch and
    the library per page instead of one per command. The page stops at its first failure (its
    later commands may need that one's output)."""
    folder.mkdir(parents=True)
    (folder / "examples").symlink_to(ROOT / "examples")
    planned = [(command, *plan(command)) for command in fenced_commands(page.read_text())]
    jobs = [{"argv": argv, "env": env} for _, what, argv, env in planned if argv is not None]
    (folder / "jobs.json").write_text(json.dumps(jobs))
    env = {**os.environ, "OMP_NUM_THREADS": "1", "D2COPLAN_CACHE": str(cache)}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), str(ROOT / "tests")])
    proc = subprocess.run(
        [sys.executable, __file__, "jobs.json", "results.json"],
        cwd=folder, env=env, capture_output=True, text=True, timeout=PAGE_TIMEOUT_S,
    )  # fmt: skip
    done = json.loads((folder / "results.json").read_text()) if proc.returncode == 0 else []
    results, k = [], 0
    for command, what, argv, _ in planned:
        if argv is None:
            results.append((command, what, 0, ""))
        elif k < len(done):
            results.append((command, what, done[k]["rc"], done[k]["tail"]))
            k += 1
        elif proc.returncode:  # the worker itself failed
            results.append((command, what, proc.returncode, proc.stderr[-2500:]))
            break
    return results


def _run_here(argv: list[str], env: dict[str, str]) -> tuple[int, str]:
    """Run ``python <argv>`` (``-m d2coplan.<entry> args``) in this process: ``(rc, output)``."""
    extra = [str(Path(p).resolve()) for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    sys.path[:0] = [p for p in extra if p not in sys.path]
    for k, v in env.items():
        if k != "PYTHONPATH":
            os.environ[k] = v
    GlobalHydra.instance().clear()
    out, rc = io.StringIO(), 0
    sys.argv = [argv[1], *argv[2:]]
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
        try:
            runpy.run_module(argv[1], run_name="__main__", alter_sys=True)
        except SystemExit as err:
            rc = err.code if isinstance(err.code, int) else (0 if err.code is None else 1)
        except BaseException:
            traceback.print_exc()
            rc = 1
    return rc, out.getvalue()


def serve(jobs_file: str, results_file: str) -> None:
    """The worker of :func:`run_page`: run the jobs in order, stop at the first failure."""
    results = []
    for job in json.loads(Path(jobs_file).read_text()):
        rc, output = _run_here(job["argv"], job["env"])
        results.append({"rc": rc, "tail": output[-2500:]})
        if rc:
            break
    Path(results_file).write_text(json.dumps(results))


def test_the_pages_have_shell_commands_and_the_parser_sees_them():
    """The extractor finds commands where a reader sees them (and only in shell blocks)."""
    text = "```bash\n# a comment line\na \\\n  b  # c\n\nd\n```\n```text\nnot a command\n```\n```python\nx = 1\n```\n"
    assert [shlex.split(c, comments=True) for c in fenced_commands(text)] == [["a", "b"], ["d"]]
    readme = fenced_commands((ROOT / "README.md").read_text())
    assert "make train" in " ".join(readme) and len(readme) >= 5
    assert sum(len(fenced_commands(p.read_text())) for p in PAGES) >= 40
    assert plan("python -m d2coplan.train --multirun hydra/sweeper=optuna_val")[0] == "compose"
    what, argv, _ = plan("python -m d2coplan.train train.epochs=3 train.resume=true")
    assert what == "run" and argv[-len(TINY_TRAIN) :][3] == "train.epochs=2"


def test_every_documented_command_runs(tmp_path):
    """All pages, two at a time; a failure names the page, the command and its output."""
    cache = tmp_path / "cache"
    before = _untracked()
    with ThreadPoolExecutor(max_workers=2) as pool:
        futures = {
            page: pool.submit(run_page, page, tmp_path / page.stem, cache)
            for page in PAGES
            if fenced_commands(page.read_text())
        }
        results = {page.name: f.result() for page, f in futures.items()}
    failed = [
        f"{name}: {cmd!r} ({what}) exited {rc}:\n{tail}"
        for name, res in results.items()
        for cmd, what, rc, tail in res
        if rc
    ]
    assert not failed, "\n\n".join(failed)
    # nothing a page runs writes into the repository (an export beside the shipped planner did)
    assert _untracked() <= before, sorted(_untracked() - before)
    ran = {name: [c for c, *_ in res] for name, res in results.items()}
    for page in futures:  # every command of every page ran (none skipped after a failure)
        assert ran[page.name] == fenced_commands(page.read_text()), page.name
    # the run folders explain themselves (docs/guide.md, Run folders)
    run = tmp_path / "guide" / "outputs" / "run1"
    notes = (run / "CHECKPOINTS.md").read_text()
    for name in ("planner.pt", "best.pt", "last.pt", "metrics.json", "logs"):
        assert f"`{name}`" in notes, name
    for path in run.rglob("*"):
        assert not path.is_dir() or any(path.iterdir()), f"empty folder {path}"
        assert not path.is_file() or path.stat().st_size > 0, f"empty file {path}"
    for csv in (run / "logs" / "scalars").glob("*.csv"):
        lines = csv.read_text().splitlines()
        assert lines[0] == f"step,{csv.stem}" and len(lines) >= 2, csv
        assert all(int(line.split(",")[0]) >= 1 for line in lines[1:]), csv


def documented_keys() -> set[str]:
    """The keys of the table under "Keys of metrics.json" in docs/guide.md."""
    text = (ROOT / "docs" / "guide.md").read_text()
    section = text.split("### Keys of metrics.json", 1)[1].split("\n## ", 1)[0]
    return set(re.findall(r"^\| `([a-z_.0-9]+)` \|", section, re.M))


def _keys(metrics: dict) -> set[str]:
    top = set(metrics)
    nested = {f"{k}.{s}" for k in ("scale", "closed_loop") for s in metrics.get(k, {})}
    return top | nested


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    """A tiny ``python -m d2coplan.train`` run folder (fresh scenes, the closed-loop line on)."""
    tmp = tmp_path_factory.mktemp("schema")
    args = ["-m", "d2coplan.train", *_tiny("train", []), f"hydra.run.dir={tmp / 'run'}"]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "D2COPLAN_CACHE": str(tmp / "cache")}
    env["PYTHONPATH"] = str(ROOT / "src")
    proc = subprocess.run([sys.executable, *args], cwd=tmp, env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return tmp / "run"


def test_metrics_json_holds_exactly_the_documented_keys(tiny_run):
    metrics = json.loads((tiny_run / "metrics.json").read_text())
    doc = documented_keys()
    assert len(doc) > 40
    assert _keys(metrics) == doc, (
        f"written, not documented: {sorted(_keys(metrics) - doc)}; "
        f"documented, not written: {sorted(doc - _keys(metrics))}"
    )


def test_metrics_json_says_what_the_numbers_are(tiny_run):
    """Fresh scenes are reported as fresh (not as the cached train split); the losses by name."""
    m = json.loads((tiny_run / "metrics.json").read_text())
    s = m["scale"]
    assert s["train_data"] == "fresh" and s["fresh_scenes_per_epoch"] == 12
    assert s["train_scenes_per_epoch"] == s["train_scenes_per_rank"] == 12
    assert s["train_scenes_total"] == 12 * s["epochs"]
    assert m["loss"] == "regret" and m["ce_weight"] == pytest.approx(0.2)
    csv = (tiny_run / "logs" / "scalars" / "val_loss.csv").read_text().splitlines()
    assert float(csv[-1].split(",")[1]) == pytest.approx(m["best_val_loss"])  # one epoch
    assert m["test_cross_entropy"] > 0 and "test_loss" not in m and "val_loss" not in m


def test_committed_docs_hold_no_machine_paths_and_nothing_tracked_is_ignored():
    """docs/REPORT.md's command line came with the report machine's absolute folder (issue 25)."""
    for page in PAGES:
        hits = re.findall(r"(?<![\w.<])/(?:work|home|tmp|root|Users)/\S*", page.read_text())
        assert not hits, (page.name, hits)
    assert portable("evaluate.docs_dir=/a/b/docs", cwd="/a/b") == "evaluate.docs_dir=docs"
    assert (
        portable("evaluate.docs_dir=/elsewhere/docs", cwd="/a/b") == "evaluate.docs_dir=<path>/docs"
    )
    assert portable("evaluate.docs_dir=docs") == "evaluate.docs_dir=docs"
    assert portable("report=cpu") == "report=cpu"
    ignored = subprocess.run(
        ["git", "ls-files", "--cached", "--ignored", "--exclude-standard"],
        cwd=ROOT, capture_output=True, text=True,
    )  # fmt: skip
    assert ignored.returncode == 0 and ignored.stdout.split() == [], ignored.stdout


def test_csv_logs_have_one_header_row_and_leave_no_empty_folder(tmp_path):
    """TorchRL's CSV files have no header and it makes empty videos/ and texts/ folders; ours
    write ``step,<name>`` once (also across a resume, which appends) and make only what is used."""
    log = make_logger("csv", tmp_path)
    assert not (tmp_path / "logs").exists()  # nothing logged yet: no folder
    for step in (1, 2):
        log.log_scalar("val_loss", 0.5 / step, step=step)
    again = make_logger("csv", tmp_path)  # a resumed run's logger appends to the same files
    again.log_scalar("val_loss", 0.1, step=3)
    lines = (tmp_path / "logs" / "scalars" / "val_loss.csv").read_text().splitlines()
    assert lines == ["step,val_loss", "1,0.5", "2,0.25", "3,0.1"]
    assert sorted(p.name for p in (tmp_path / "logs").iterdir()) == ["scalars"]
    notes = run_notes(tmp_path)
    assert "`logs`" in notes and "planner.pt" not in notes  # only what the folder holds


if __name__ == "__main__":  # the worker of run_page
    serve(sys.argv[1], sys.argv[2])

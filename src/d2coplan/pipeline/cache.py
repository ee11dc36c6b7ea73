"""Train-or-reuse: a cache of trained planners (and whole experiments) keyed by their config.

:func:`train_or_reuse` hashes everything that determines a trained D2CoPlan -- the world, the
dataset (``data`` without ``cache_dir``), the planner (without ``checkpoint``), the training
schedule (without keys that only change logging, such as ``progress``/``logger``/``threads``) and
``seed`` -- and looks for ``<cache>/planners/<key>/planner.pt``. On a miss it trains with
:func:`d2coplan.pipeline.train_planner` into a temporary folder beside it and renames the folder into
place, so a reader never sees half a cache entry and two racing writers keep one of two identical
results. On a hit it trains nothing and logs what it reused.

:func:`run_or_reuse` does the same for any experiment that writes a folder (the report uses it for
the map-predictor regimes, whose models are not plain planner checkpoints).

The cache root is ``<data.cache_dir>/planners`` (``.cache/d2coplan`` when ``data.cache_dir`` is
null); pass ``cache_dir`` to put it elsewhere. The device is not part of the key: a model trained on
a GPU is reused on the CPU and vice versa (the manifest records where it was trained).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import shutil
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..files import atomic_write_text
from ..nn.checkpoint import load_model
from ..paths import BEST_FILE, LAST_FILE, resolve_path
from .planner import METRICS_FILE, PLANNER_FILE, train_planner, world_of

if TYPE_CHECKING:
    from ..config.types import Config

log = logging.getLogger(__name__)

CACHE_VERSION = 1
"""Bumped when the meaning of a cache entry changes (old entries are then never hit)."""

MANIFEST = "manifest.json"
# train keys that change what is printed or logged, never the weights
TRAIN_KEYS_IGNORED = (
    *("resume", "logger", "progress", "eval_trials", "eval_batch_size", "threads"),
    *("closed_loop_episodes", "closed_loop_steps"),  # python -m d2coplan.train's closed-loop line
)
# files of a training run that the cache does not need (optimizer state, duplicate weights)
_DROPPED = (LAST_FILE, BEST_FILE)


@dataclass
class Reuse:
    """One train-or-reuse (or run-or-reuse) outcome."""

    kind: str  # "planner" or an experiment name
    key: str  # hex digest of the key payload
    folder: Path  # the cache entry
    reused: bool  # True: nothing was trained now
    seconds: float  # wall time of this call (training time on a miss)
    trained_s: float  # wall time of the original training
    created: str  # when the entry was written (UTC, ISO 8601)
    checkpoint: Path | None = None  # planner.pt of a planner entry
    metrics: dict[str, Any] = field(default_factory=dict)  # what the training run returned
    label: str = ""  # short human description, e.g. "trained on N=20, density 0.15"

    def describe(self) -> str:
        """One line for logs and the report: reused or trained, key, folder."""
        verb = "reused" if self.reused else "trained"
        extra = f" (trained in {self.trained_s:.0f} s on {self.created})" if self.reused else ""
        what = f"{self.kind} {self.label}".strip()
        return f"{verb} {what} [key {self.key}] from {self.folder}{extra}"

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly view (paths as strings, metrics dropped)."""
        d = asdict(self)
        d.pop("metrics")
        return {k: str(v) if isinstance(v, Path) else v for k, v in d.items()}


def _plain(node: Any) -> Any:
    """A config dataclass (or plain data) as JSON-ready data: dicts, lists and scalars."""
    if dataclasses.is_dataclass(node) and not isinstance(node, type):
        return {f.name: _plain(getattr(node, f.name)) for f in dataclasses.fields(node)}
    if isinstance(node, dict):
        return {k: _plain(v) for k, v in node.items()}
    if isinstance(node, list | tuple):
        return [_plain(v) for v in node]
    return node


def _strip(x: Any, keys: tuple[str, ...]) -> Any:
    if isinstance(x, dict):
        return {k: _strip(v, keys) for k, v in x.items() if k not in keys}
    if isinstance(x, list | tuple):
        return [_strip(v, keys) for v in x]
    return x


def digest(payload: Any) -> str:
    """Stable 16-hex-digit SHA-256 of a JSON-serialisable payload (keys sorted)."""
    text = json.dumps(payload, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def planner_key_payload(config: Config) -> dict[str, Any]:
    """Everything that determines a trained planner of ``config`` (world, data, planner, train,
    seed); the same for a config however it was built (composed, replaced or patched)."""

    data = _strip(_plain(config.data), ("cache_dir",))
    planner = _strip(_plain(config.planner), ("checkpoint",))
    train = _strip(_plain(config.train), TRAIN_KEYS_IGNORED)
    if not train.get("comm_drop"):  # 0 trains exactly as before the key existed: same cache key
        train.pop("comm_drop", None)
    return {
        "version": CACHE_VERSION,
        "kind": "planner",
        "world": world_of(config.world).to_dict(),
        "data": data,
        "planner": planner,
        "train": train,
        "seed": int(config.seed),
    }


def planner_key(config: Config) -> str:
    """The cache key of the planner that ``config`` trains."""
    return digest(planner_key_payload(config))


def cache_root(config: Config | None = None, cache_dir: str | os.PathLike | None = None) -> Path:
    """``cache_dir`` if given, else ``<data.cache_dir>`` (``.cache/d2coplan`` when null)."""

    if cache_dir is not None:
        return resolve_path(str(cache_dir))
    base = None if config is None else getattr(config.data, "cache_dir", None)
    return resolve_path(str(base) if base is not None else ".cache/d2coplan")


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def _read_manifest(folder: Path, key: str) -> dict[str, Any] | None:
    try:
        m = json.loads((folder / MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    return m if m.get("key") == key else None


def _publish(tmp: Path, final: Path) -> bool:
    """Rename ``tmp`` to ``final``; ``False`` (and ``tmp`` removed) when another writer won."""
    try:
        os.rename(tmp, final)
        return True
    except OSError:
        if final.exists():
            shutil.rmtree(tmp, ignore_errors=True)
            return False
        raise


def _entry(
    kind: str,
    key: str,
    payload: dict[str, Any],
    root: Path,
    build: Callable[[Path], dict[str, Any]],
    valid: Callable[[Path], bool],
    label: str,
) -> tuple[dict[str, Any], Path, bool, float]:
    """Shared cache logic: ``(manifest, folder, reused, seconds)``."""
    t0 = time.perf_counter()
    folder = root / f"{kind}-{key}"
    for path in (root, folder):  # refuse before any training: a file where a folder must go
        if path.exists() and not path.is_dir():
            raise NotADirectoryError(
                f"cache entry path {path} is a file, not a folder; move it away or set "
                "data.cache_dir (or evaluate.cache_dir) to another folder"
            )
    manifest = _read_manifest(folder, key)
    if manifest is not None and valid(folder):
        log.info("reused %s %s [key %s] from %s", kind, label, key, folder)
        return manifest, folder, True, time.perf_counter() - t0
    if folder.exists():  # stale or corrupted entry: move it aside, never build into it
        log.warning("cache entry %s is incomplete or corrupted; rebuilding it", folder)
        shutil.rmtree(folder, ignore_errors=True)
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=root, prefix=f".{kind}-{key}."))
    try:
        result = build(tmp)
        manifest = {
            "key": key,
            "kind": kind,
            "label": label,
            "payload": payload,
            "created": _now(),
            "trained_s": time.perf_counter() - t0,
            "result": result,
        }
        atomic_write_text(
            json.dumps(manifest, indent=2, sort_keys=True, default=str), tmp / MANIFEST
        )
        if not _publish(tmp, folder):
            manifest = _read_manifest(folder, key) or manifest
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    log.info("trained %s %s [key %s] into %s", kind, label, key, folder)
    return manifest, folder, False, time.perf_counter() - t0


def _checkpoint_loads(folder: Path, trusted_modules: tuple[str, ...] = ()) -> bool:
    """Whether the cached ``planner.pt`` in ``folder`` loads (with the run's trusted modules)."""

    try:
        load_model(folder / PLANNER_FILE, trusted_modules=trusted_modules)
        return True
    except Exception as err:  # noqa: BLE001 - any unreadable file means "rebuild"
        log.warning("cached checkpoint %s does not load (%s)", folder / PLANNER_FILE, err)
        return False


def train_or_reuse(
    config: Config, cache_dir: str | os.PathLike | None = None, label: str = ""
) -> Reuse:
    """The planner that ``config`` trains: from the cache when its key is there, else trained now."""

    payload = planner_key_payload(config)
    key = digest(payload)
    root = cache_root(config, cache_dir) / "planners"
    if not label:
        label = f"N={config.data.n_robots}, density={config.world.density}"

    def build(tmp: Path) -> dict[str, Any]:
        planner = dataclasses.replace(config.planner, checkpoint=None)
        world = world_of(config.world)
        metrics = train_planner(
            world, planner, config.data, config.train, tmp, config.seed, config.device
        )
        for name in _DROPPED:
            (tmp / name).unlink(missing_ok=True)
        assert (tmp / PLANNER_FILE).is_file(), "train_planner wrote no planner.pt"
        (tmp / METRICS_FILE).unlink(missing_ok=True)  # the manifest holds the metrics
        metrics.pop("checkpoint", None)
        return metrics

    trusted = tuple(getattr(config.planner, "trusted_modules", ()))

    def loads(folder: Path) -> bool:
        return _checkpoint_loads(folder, trusted)

    manifest, folder, reused, seconds = _entry("planner", key, payload, root, build, loads, label)
    metrics = dict(manifest.get("result") or {})
    metrics["checkpoint"] = str(folder / PLANNER_FILE)
    return _reuse(
        "planner",
        key,
        folder,
        reused,
        seconds,
        manifest,
        label,
        metrics=metrics,
        checkpoint=folder / PLANNER_FILE,
    )


def run_or_reuse(
    kind: str,
    payload: dict[str, Any],
    run: Callable[[Path], dict[str, Any]],
    root: str | os.PathLike,
    label: str = "",
) -> Reuse:
    """``run(folder) -> dict`` once per ``(kind, payload)``; later calls return the cached folder."""
    payload = {"version": CACHE_VERSION, "kind": kind, **payload}
    key = digest(payload)
    manifest, folder, reused, seconds = _entry(
        kind, key, payload, Path(root) / "experiments", run, lambda f: True, label
    )
    return _reuse(kind, key, folder, reused, seconds, manifest, label)


def _reuse(
    kind: str,
    key: str,
    folder: Path,
    reused: bool,
    seconds: float,
    manifest: dict[str, Any],
    label: str,
    **fields: Any,
) -> Reuse:
    """The :class:`Reuse` record of a cache entry (its manifest's result as ``metrics``)."""
    fields.setdefault("metrics", dict(manifest.get("result") or {}))
    return Reuse(
        kind=kind,
        key=key,
        folder=folder,
        reused=reused,
        seconds=seconds,
        trained_s=float(manifest.get("trained_s", 0.0)),
        created=str(manifest.get("created", "")),
        label=label,
        **fields,
    )


__all__ = [
    "Reuse",
    "cache_root",
    "digest",
    "planner_key",
    "planner_key_payload",
    "run_or_reuse",
    "train_or_reuse",
]

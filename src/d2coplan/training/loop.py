"""A small reusable trainer: Adam + cosine annealing, best-validation weights, checksummed checkpoints.

The planner run (``python -m d2coplan.train``) and the map-predictor regimes all train through
:func:`fit`: a regime only says which parameters learn (``params``), from which loss (``loss_fn``)
and over which batches. ``resume=True`` continues from ``last.pt`` and gives bit-for-bit the same
weights as an uninterrupted run with the same seed: the model, optimizer, scheduler, torch's global
RNG (dropout) and the shuffle generator are all saved after every epoch.

Files in ``out_dir`` (both in the one checkpoint format of :mod:`d2coplan.nn.checkpoint`, atomic
and checksummed): ``best.pt`` (kind ``best``: ``{"model": state_dict, "epoch", "val_loss"}``),
``last.pt`` (kind ``train_state``: the whole training state) and the logger's folder (``logs/``).

Resume is honest: a resumed run must use the same schedule (a new ``lr`` or ``weight_decay`` is
refused with the reason) and the same ``context`` (e.g. world and dataset); more ``epochs`` stretch
the cosine schedule for real, from the learning rate the longer schedule has at that epoch. A
non-finite loss stops training with an error; ``last.pt`` keeps the last good epoch.
"""

from __future__ import annotations

import contextlib
import copy
import logging
import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn

from ..distributed import Dist, all_sum, barrier, gather
from ..nn.checkpoint import read_checkpoint, write_checkpoint
from ..paths import BEST_FILE, LAST_FILE
from ..progress import progress
from .config import TrainConfig
from .loggers import LOG_DIR, make_logger
from .losses import LossFn
from .resume import check_resumable, stretched_schedule

log = logging.getLogger(__name__)


BEST, LAST = BEST_FILE, LAST_FILE


@dataclass
class FitResult:
    """What :func:`fit` returns; the model holds the best-validation weights afterwards."""

    best_val_loss: float
    best_epoch: int  # 1-based epoch of the best validation loss (0: no epoch ran)
    history: list[dict[str, float]] = field(default_factory=list)  # one record per epoch
    best_path: Path | None = None
    last_path: Path | None = None
    log_dir: Path | None = None
    resumed_from: int = 0  # epochs already done when this call started (resume)
    wall_s: float = 0.0  # wall time of this call


def _to(batch: Any, device: torch.device) -> Any:
    if device.type != "cpu" and hasattr(batch, "to"):
        return batch.to(device)
    return batch


class Trainer:
    """Adam + CosineAnnealingLR over ``params`` (default: the model's trainable parameters).

    Args:
        model: the module whose ``state_dict`` is checkpointed (may hold frozen parts).
        loss_fn: ``loss_fn(batch) -> (mean loss, n_correct, n_total)``.
        train_batches: ``train_batches(generator) -> iterable of batches``; shuffle with the
            generator it is given (it is saved and restored on resume).
        val_batches: ``val_batches() -> iterable of batches``; scored in eval mode, no grad.
        options: :class:`~d2coplan.training.TrainConfig`.
        out_dir: where ``best.pt``, ``last.pt`` and the logs go (``None``: keep nothing on disk).
        params: parameters to learn (e.g. only the map predictor's); default all trainable ones.
        train_modules: modules put in train mode while training (default: the whole model); the
            rest of the model stays in eval mode (e.g. a frozen planner without dropout).
        device: batches that have ``.to`` are moved there.
        callbacks: called as ``cb(epoch, record)`` after every epoch (its checkpoint is written).
        seed: seeds torch's global RNG (dropout) and the shuffle generator.
        context: plain data the run depends on (e.g. world and dataset config), stored in
            ``last.pt``; resuming with a different context is refused naming what differs.
        dist: the ranks of a data-parallel run (:mod:`d2coplan.distributed`; default one rank).
            ``loss_fn`` must then call the DDP-wrapped model; rank ``r`` seeds with ``seed + r``,
            rank 0 alone writes files and logs, every rank's RNG state goes into ``last.pt``,
            and a resume with another world size is refused. The logged training loss and
            accuracy are rank 0's (its shard); the validation sums (loss x robots, correct,
            robots) are added over the ranks, so with ``val_batches`` giving each rank its part of
            the split (:func:`~d2coplan.distributed.spread`) they are those of the whole split.
        val_loss_fn: the loss for validation (default ``loss_fn``); give one on the unwrapped
            model so that validation, whose batch count may differ between ranks, runs no DDP
            collective.
    """

    def __init__(
        self,
        model: nn.Module,
        loss_fn: LossFn,
        train_batches: Callable[[torch.Generator], Iterable],
        val_batches: Callable[[], Iterable],
        options: TrainConfig,
        out_dir: str | Path | None,
        params: Iterable[nn.Parameter] | None = None,
        train_modules: Sequence[nn.Module] | None = None,
        device: torch.device | str = "cpu",
        callbacks: Sequence[Callable[[int, dict], None]] = (),
        seed: int = 0,
        context: dict[str, Any] | None = None,
        dist: Dist | None = None,
        val_loss_fn: LossFn | None = None,
    ) -> None:
        self.model = model
        self.loss_fn = loss_fn
        self.val_loss_fn = loss_fn if val_loss_fn is None else val_loss_fn
        self.train_batches = train_batches
        self.val_batches = val_batches
        self.options = options
        self.out_dir = None if out_dir is None else Path(out_dir)
        params = [p for p in (model.parameters() if params is None else params) if p.requires_grad]
        if not params:
            raise ValueError("nothing to train: no parameter with requires_grad=True")
        self.params = params
        self.train_modules = list(train_modules) if train_modules is not None else [model]
        self.device = torch.device(device)
        self.callbacks = list(callbacks)
        self.seed, self.context = int(seed), dict(context or {})
        self.optimizer = torch.optim.Adam(params, lr=options.lr, weight_decay=options.weight_decay)
        self.scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(
            self.optimizer, T_max=max(1, options.epochs), eta_min=options.lr_min
        )
        self.generator = torch.Generator()
        self.dist = dist or Dist()

    # -- state ----------------------------------------------------------------------------------

    def _rng(self) -> dict:
        rng = {"torch_rng": torch.get_rng_state(), "generator": self.generator.get_state()}
        if torch.cuda.is_available():
            rng["cuda_rng"] = torch.cuda.get_rng_state_all()
        return rng

    def _state(self, epoch: int, best: dict, history: list, logger, ranks: list) -> dict:
        state = {
            "epoch": epoch,
            "model": self.model.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(),
            "torch_rng": torch.get_rng_state(),
            "generator": self.generator.get_state(),
            "best": best,
            "history": history,
            "options": asdict(self.options),
            "context": self.context,
            "world_size": self.dist.world_size,
        }
        if torch.cuda.is_available():
            state["cuda_rng"] = torch.cuda.get_rng_state_all()
        if self.dist.active:
            state["ranks"] = ranks  # every rank's RNG state (dropout, shuffle), in rank order
        if logger is not None and hasattr(logger, "state_dict"):
            # some loggers cannot be checkpointed; their logs just continue
            with contextlib.suppress(Exception):
                state["logger"] = logger.state_dict()
        return state

    def _check_resumable(self, state: dict, path: Path) -> None:
        """Refuse a resume whose schedule (other than ``epochs``), context or world size differ."""
        check_resumable(state, path, self.options, self.context, self.dist.world_size)

    def _load(self, state: dict) -> None:
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.scheduler.load_state_dict(state["scheduler"])
        self.scheduler = stretched_schedule(
            self.optimizer, self.scheduler, self.options, int(state["epoch"])
        )
        rng = state["ranks"][self.dist.rank] if self.dist.active else state
        torch.set_rng_state(rng["torch_rng"])
        self.generator.set_state(rng["generator"])
        if "cuda_rng" in rng and torch.cuda.is_available():
            torch.cuda.set_rng_state_all(rng["cuda_rng"])

    # -- one pass -------------------------------------------------------------------------------

    def _set_mode(self, training: bool) -> None:
        self.model.train(False)
        if training:
            for m in self.train_modules:
                m.train(True)

    def _run(self, batches: Iterable, training: bool, bar=None) -> tuple[float, float]:
        self._set_mode(training)
        loss_sum, correct, total = 0.0, 0, 0
        loss_fn = self.loss_fn if training else self.val_loss_fn
        with torch.set_grad_enabled(training):
            for batch in batches:
                loss, n_correct, n_total = loss_fn(_to(batch, self.device))
                if not bool(torch.isfinite(loss.detach())):
                    raise FloatingPointError(
                        f"non-finite {'training' if training else 'validation'} loss {float(loss.detach())}: "
                        "training stopped (last.pt keeps the last good epoch); lower train.lr"
                    )
                if training:
                    self.optimizer.zero_grad(set_to_none=True)
                    loss.backward()
                    self.optimizer.step()
                loss_sum += float(loss.detach()) * int(n_total)
                correct += int(n_correct)
                total += int(n_total)
                if bar is not None and total:
                    # refresh=False: the bar's own interval decides when to redraw (a log gets few)
                    bar.set_postfix(
                        loss=f"{loss_sum / total:.4f}", acc=f"{correct / total:.3f}", refresh=False
                    )
        if not training and self.dist.active:  # every rank scored its part of the split
            loss_sum, correct, total = all_sum([loss_sum, correct, total], self.dist, self.device)
        if total == 0:
            return math.nan, math.nan
        return loss_sum / total, correct / total

    # -- the loop -------------------------------------------------------------------------------

    def fit(self) -> FitResult:
        """Train for ``options.epochs`` epochs (minus those already in ``last.pt`` on resume)."""
        t0 = time.perf_counter()
        opts = self.options
        best: dict[str, Any] = {"val_loss": math.inf, "epoch": 0, "model": None}
        history: list[dict[str, float]] = []
        start = 0
        last_path = best_path = None
        main = self.dist.is_main
        if self.out_dir is not None:
            if main:
                self.out_dir.mkdir(parents=True, exist_ok=True)
            last_path, best_path = self.out_dir / LAST, self.out_dir / BEST
        torch.manual_seed(self.seed + self.dist.rank)
        self.generator.manual_seed(self.seed + self.dist.rank)
        saved = None
        if opts.resume:
            if last_path is not None and last_path.is_file():
                saved = read_checkpoint(last_path, "train_state")["state"]
                self._check_resumable(saved, last_path)
                self._load(saved)
                best, history, start = saved["best"], list(saved["history"]), int(saved["epoch"])
                log.info("resuming from %s after epoch %d", last_path, start)
            else:
                log.warning("resume=True but %s does not exist: starting from scratch", last_path)
        logger = make_logger(opts.logger, self.out_dir) if self.out_dir and main else None
        if saved is not None and logger is not None and "logger" in saved:
            try:
                logger.load_state_dict(saved["logger"])
            except Exception as err:  # logs keep going even if counters are not restored
                log.warning("could not restore the logger state (%s)", err)

        bar = progress(
            total=opts.epochs,
            initial=start,
            desc="training",
            unit="epoch",
            disable=not (opts.progress and main),
        )
        try:
            for epoch in range(start + 1, opts.epochs + 1):
                te = time.perf_counter()
                lr = self.optimizer.param_groups[0]["lr"]
                train_loss, train_acc = self._run(self.train_batches(self.generator), True, bar)
                val_loss, val_acc = self._run(self.val_batches(), False)
                self.scheduler.step()
                record = {
                    "epoch": epoch,
                    "lr": lr,
                    "train_loss": train_loss,
                    "train_accuracy": train_acc,
                    "val_loss": val_loss,
                    "val_accuracy": val_acc,
                    "epoch_s": time.perf_counter() - te,
                }
                history.append(record)
                if val_loss < best["val_loss"] or best["model"] is None:
                    best = {
                        "val_loss": val_loss,
                        "epoch": epoch,
                        "model": copy.deepcopy(self.model.state_dict()),
                    }
                    if best_path is not None and main:
                        write_checkpoint(
                            best_path,
                            "best",
                            {"model": best["model"], "epoch": epoch, "val_loss": val_loss},
                        )
                if logger is not None:
                    for k, v in record.items():
                        if k != "epoch":
                            logger.log_scalar(k, float(v), step=epoch)
                ranks = gather(self._rng(), self.dist) if self.dist.active else []
                if last_path is not None and main:
                    write_checkpoint(
                        last_path, "train_state", self._state(epoch, best, history, logger, ranks)
                    )
                barrier(self.dist)  # the others wait until rank 0 has written this epoch
                bar.update(1)
                bar.set_postfix(
                    loss=f"{train_loss:.4f}",
                    acc=f"{train_acc:.3f}",
                    val_loss=f"{val_loss:.4f}",
                    val_acc=f"{val_acc:.3f}",
                    refresh=False,
                )
                for cb in self.callbacks:
                    cb(epoch, record)
        finally:
            bar.close()
        if best["model"] is not None:
            self.model.load_state_dict(best["model"])
        return FitResult(
            best_val_loss=float(best["val_loss"]),
            best_epoch=int(best["epoch"]),
            history=history,
            best_path=best_path if best_path is not None and best_path.is_file() else None,
            last_path=last_path if last_path is not None and last_path.is_file() else None,
            log_dir=None if logger is None or self.out_dir is None else self.out_dir / LOG_DIR,
            resumed_from=start,
            wall_s=time.perf_counter() - t0,
        )


def fit(
    model: nn.Module,
    loss_fn: LossFn,
    train_batches: Callable[[torch.Generator], Iterable],
    val_batches: Callable[[], Iterable],
    options: TrainConfig,
    out_dir: str | Path | None = None,
    **kwargs: Any,
) -> FitResult:
    """Train ``model`` with :class:`Trainer` (see there for the arguments) and return the result."""
    return Trainer(model, loss_fn, train_batches, val_batches, options, out_dir, **kwargs).fit()

"""TorchRL loggers for training runs (csv by default; tensorboard and wandb when installed).

The csv logger is TorchRL's ``CSVLogger`` with two changes, so that a run folder explains itself:
every ``logs/scalars/<name>.csv`` starts with a header row ``step,<name>``, and no empty folder
is left behind (TorchRL makes ``videos/`` and ``texts/`` up front; here they appear on first use).
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
from pathlib import Path

from torchrl.record.loggers import CSVLogger
from torchrl.record.loggers.csv import CSVExperiment

LOG_DIR = "logs"


class HeaderCSVExperiment(CSVExperiment):
    """TorchRL's CSV experiment writing a ``step,<name>`` header row first in every scalar file."""

    def __init__(self, log_dir: str, **kwargs) -> None:
        super().__init__(log_dir, **kwargs)
        for sub in ("videos", "texts", "scalars", ""):  # made again on first use
            with contextlib.suppress(OSError):  # not empty (a resumed run's logs): kept
                os.rmdir(os.path.join(log_dir, sub))

    def add_scalar(self, name: str, value: float, global_step: int | None = None) -> None:
        """Append ``step,value`` to ``scalars/<name>.csv``, after its header row when it is new."""
        path = os.path.join(self.log_dir, "scalars", name + ".csv")
        if path not in self.files and (not os.path.isfile(path) or os.path.getsize(path) == 0):
            os.makedirs(os.path.dirname(path), exist_ok=True)
            with open(path, "w") as f:
                f.write(f"step,{name}\n")
        super().add_scalar(name, value, global_step)


class HeaderCSVLogger(CSVLogger):
    """TorchRL's ``CSVLogger`` on a :class:`HeaderCSVExperiment` (header rows, no empty folders)."""

    def _create_experiment(self) -> HeaderCSVExperiment:
        return HeaderCSVExperiment(
            os.path.join(self.log_dir, self.exp_name),
            video_format=self.video_format,
            video_fps=self.video_fps,
        )


def make_logger(kind: str, out_dir: Path, exp_name: str = LOG_DIR):
    """A torchrl logger writing under ``out_dir/exp_name`` (``None`` for ``kind="none"``)."""
    if kind == "none":
        return None
    if kind == "csv":
        return HeaderCSVLogger(exp_name=exp_name, log_dir=str(out_dir))
    if kind == "tensorboard":
        if importlib.util.find_spec("tensorboard") is None:
            raise ImportError(
                "train.logger=tensorboard needs the tensorboard package (pip install tensorboard); "
                "or use train.logger=csv"
            )
        from torchrl.record.loggers import TensorboardLogger

        return TensorboardLogger(exp_name=exp_name, log_dir=str(out_dir))
    if kind == "wandb":
        if importlib.util.find_spec("wandb") is None:
            raise ImportError(
                "train.logger=wandb needs the wandb package (pip install wandb); "
                "or use train.logger=csv"
            )
        from torchrl.record.loggers import WandbLogger

        return WandbLogger(exp_name=exp_name, save_dir=str(out_dir), project="d2coplan")
    raise ValueError(f"logger={kind!r} is unknown; allowed: csv, tensorboard, wandb, none")

"""TorchRL loggers for training runs (csv by default; tensorboard and wandb when installed)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

LOG_DIR = "logs"


def make_logger(kind: str, out_dir: Path, exp_name: str = LOG_DIR):
    """A torchrl logger writing under ``out_dir/exp_name`` (``None`` for ``kind="none"``)."""
    if kind == "none":
        return None
    if kind == "csv":
        from torchrl.record.loggers import CSVLogger

        return CSVLogger(exp_name=exp_name, log_dir=str(out_dir))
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

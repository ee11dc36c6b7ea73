"""Progress bars that keep logs short: a terminal gets a live bar, a log file a few lines a minute."""

from __future__ import annotations

import sys
from collections.abc import Iterable
from typing import IO, Any

import tqdm.autonotebook
import tqdm.std
from tqdm.auto import tqdm as auto_tqdm

#: seconds between redraws when the bar's stream is not a terminal (a log file, a pipe, CI)
LOG_INTERVAL_S = 20.0


def is_terminal(stream: IO[str] | None) -> bool:
    """True when ``stream`` (``sys.stderr`` for ``None``) is an interactive terminal or a notebook."""
    if tqdm.autonotebook.tqdm is not tqdm.std.tqdm:  # a notebook widget redraws in place
        return True
    stream = sys.stderr if stream is None else stream
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):  # no isatty, or a closed stream
        return False


def progress(
    iterable: Iterable[Any] | None = None,
    total: float | None = None,
    desc: str | None = None,
    disable: bool | None = False,
    file: IO[str] | None = None,
    **kwargs: Any,
) -> auto_tqdm:
    """A ``tqdm`` bar over ``iterable`` (or ``total`` steps, advanced with ``update``).

    On a terminal it is a plain ``tqdm``; when its stream (``file``, default ``sys.stderr``) is
    not a terminal it redraws at most every :data:`LOG_INTERVAL_S` seconds (plus the final line),
    so a log holds a few bar lines a minute instead of thousands. ``kwargs`` go to ``tqdm``; an
    explicit ``mininterval`` wins.
    """
    if not is_terminal(file):
        kwargs.setdefault("mininterval", LOG_INTERVAL_S)
        # tqdm's monitor thread forces a redraw after maxinterval; keep it from undoing the above
        kwargs["maxinterval"] = max(kwargs.get("maxinterval", 10.0), kwargs["mininterval"])
    return auto_tqdm(iterable, total=total, desc=desc, disable=disable, file=file, **kwargs)

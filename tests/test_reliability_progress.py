"""Progress bars in logs: a stream that is not a terminal gets a few redraws a minute, not thousands."""

from __future__ import annotations

import io
import time

import pytest
import torch

from d2coplan.data.cache import generate_chunks
from d2coplan.progress import LOG_INTERVAL_S, is_terminal, progress


class FakeTerminal(io.StringIO):
    """A text stream that says it is a terminal."""

    def isatty(self) -> bool:
        return True


def _redraws(text: str) -> int:
    return text.count("\r")


def test_bar_into_a_log_redraws_only_at_start_and_end() -> None:
    log = io.StringIO()
    for _ in progress(range(30), desc="work", file=log):
        time.sleep(0.02)  # 0.6 s: a default tqdm (mininterval 0.1 s) redraws about 6 times
    assert LOG_INTERVAL_S >= 15
    assert 1 <= _redraws(log.getvalue()) <= 2
    assert "30/30" in log.getvalue()  # the final state is still written


def test_bar_on_a_terminal_stays_live() -> None:
    term = FakeTerminal()
    assert is_terminal(term) and not is_terminal(io.StringIO())
    bar = progress(total=10, file=term)
    assert bar.mininterval == pytest.approx(0.1)  # tqdm's default
    for _ in range(10):
        time.sleep(0.03)
        bar.update(1)
    bar.close()
    assert _redraws(term.getvalue()) >= 3


def test_explicit_mininterval_and_disable_win() -> None:
    log = io.StringIO()
    bar = progress(total=3, file=log, mininterval=0.5)
    assert bar.mininterval == 0.5 and bar.maxinterval >= 0.5
    bar.close()
    quiet = io.StringIO()
    for _ in progress(range(5), file=quiet, disable=True):
        pass
    assert quiet.getvalue() == ""


def test_dataset_generation_bar_is_quiet_in_a_log(capsys: pytest.CaptureFixture[str]) -> None:
    def slow(m: int, g: torch.Generator) -> tuple[torch.Tensor]:
        time.sleep(0.12)
        return (torch.zeros(m),)

    generate_chunks(10, 1, 0, slow, "labelling", progress=True, workers=1)
    err = capsys.readouterr().err  # captured: not a terminal
    assert "labelling" in err and "10/10" in err
    assert _redraws(err) <= 2, err  # a plain tqdm redraws after every 0.12 s chunk

"""Scoring planners against a reference: one-step test scenes
(:mod:`~d2coplan.evaluation.scoring`), closed-loop episodes
(:mod:`~d2coplan.evaluation.closed_loop`), and paired bootstrap intervals for every "A beats B"
claim."""

from .closed_loop import (
    baseline_policies,
    compare,
    episode_rewards,
    episode_targets,
    per_step_ratio,
)
from .scoring import INTERVALS, ROWS, format_interval, format_table, paired_bootstrap, score_test

__all__ = [
    "INTERVALS",
    "ROWS",
    "baseline_policies",
    "compare",
    "episode_rewards",
    "episode_targets",
    "format_interval",
    "format_table",
    "paired_bootstrap",
    "per_step_ratio",
    "score_test",
]

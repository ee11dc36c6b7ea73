"""TorchRL environments: closed-loop coverage episodes, and any planner as a policy."""

from .coverage import REWARDS, CoverageEnv
from .policy import ACTION_KEY, POSITION_KEY, PlannerPolicy

__all__ = ["ACTION_KEY", "POSITION_KEY", "REWARDS", "CoverageEnv", "PlannerPolicy"]

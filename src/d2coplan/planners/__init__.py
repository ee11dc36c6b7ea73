"""Planners: scenes in, one action per robot out (Expert, DG, Random, and the learned D2CoPlan)."""

from .base import Planner, make_planner
from .classical import DecentralizedGreedy, Expert, RandomPlanner
from .greedy import box_sums, greedy_assign, summed_area

__all__ = [
    "DecentralizedGreedy",
    "Expert",
    "Planner",
    "RandomPlanner",
    "box_sums",
    "greedy_assign",
    "make_planner",
    "summed_area",
]

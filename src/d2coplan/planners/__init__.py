"""Planners: scenes in, one action per robot out (Expert, DG, Random, and the learned D2CoPlan)."""

from .base import PLANNERS, Planner, canonical_name, make_planner
from .classical import DecentralizedGreedy, Expert, RandomPlanner
from .greedy import box_sums, greedy_assign, summed_area
from .learned import LearnedPlanner, check_world, load_planner, planner_file, read_planner

__all__ = [
    "PLANNERS",
    "DecentralizedGreedy",
    "Expert",
    "LearnedPlanner",
    "Planner",
    "RandomPlanner",
    "box_sums",
    "canonical_name",
    "check_world",
    "greedy_assign",
    "load_planner",
    "make_planner",
    "planner_file",
    "read_planner",
    "summed_area",
]

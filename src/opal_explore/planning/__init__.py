"""Grid search (Dijkstra/A*), line-of-sight shortcut, time-parametrised trajectories, planner cost."""

from opal_explore.planning.cost import heading_change, planner_cost
from opal_explore.planning.search import (
    DistanceField,
    GridPlanner,
    path_length,
    segment_free,
    shortcut,
)
from opal_explore.planning.trajectory import (
    Trajectory,
    braking_trajectory,
    check_limits,
    pan_trajectory,
    time_parametrize,
)

__all__ = [
    "DistanceField",
    "GridPlanner",
    "Trajectory",
    "braking_trajectory",
    "check_limits",
    "heading_change",
    "pan_trajectory",
    "path_length",
    "planner_cost",
    "segment_free",
    "shortcut",
    "time_parametrize",
]

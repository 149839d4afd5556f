"""Global path planning on the simulator's map (not the RL stack): the occupancy grid, the path search (A*,
distance fields), the per-world waypoint `Guide` and the `Navigator` that combines a path with the local action
as `planner.mode` says (`PlannerConfig`: the `planner.*` settings of `qnav train` and `qnav evaluate`)."""

from qnav.planning.grid import Grid, occupancy_grid
from qnav.planning.guide import Guide
from qnav.planning.navigate import Mode, Navigator, PlannerConfig, with_navigator
from qnav.planning.search import DistanceFields, astar, path_length

__all__ = [
    "DistanceFields",
    "Grid",
    "Guide",
    "Mode",
    "Navigator",
    "PlannerConfig",
    "astar",
    "occupancy_grid",
    "path_length",
    "with_navigator",
]

"""Global path planning on the simulator's map (not the RL stack): occupancy grid, A*, distance fields, the
per-world waypoint guide and the ways to combine a path with the local action."""

from qnav.planning.grid import Grid, occupancy_grid
from qnav.planning.guide import Guide
from qnav.planning.navigate import Mode, Navigator, PlannerConfig
from qnav.planning.planner import DistanceFields, astar, path_length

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
]

"""Global path planning on the simulator's map (not the RL stack): the occupancy grid, the path search (A*,
distance fields), the per-world waypoint `Guide` and the `Navigator` that combines a path with the local action
as `planner.mode` says (`PlannerConfig`: the `planner.*` settings of `qnav train` and `qnav evaluate`), and the
planners that choose the action on their own: A* + DWA (`dwa`) and the privileged oracle (`oracle`)."""

from qnav.planning.dwa import DWAConfig, DynamicWindow
from qnav.planning.grid import Grid, occupancy_grid
from qnav.planning.guide import Guide
from qnav.planning.navigate import PLANNERS, Mode, Navigator, PlannerConfig, with_navigator
from qnav.planning.oracle import Oracle, OracleConfig
from qnav.planning.search import DistanceFields, GeodesicLength, astar, path_length

__all__ = [
    "PLANNERS",
    "DWAConfig",
    "DistanceFields",
    "DynamicWindow",
    "GeodesicLength",
    "Grid",
    "Guide",
    "Mode",
    "Navigator",
    "Oracle",
    "OracleConfig",
    "PlannerConfig",
    "astar",
    "occupancy_grid",
    "path_length",
    "with_navigator",
]

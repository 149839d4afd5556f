"""The map the path search sees: an occupancy grid of the walls, inflated by the robot's radius.

A cell is free when the robot, centred there, clears every wall by `clearance` (>= 0) and, in a layout with a
reachable grid (`qnav.sim.layouts.grid_of`: the presets beyond the office, procedural plans, maps), lies in the
space the robot can reach, not inside furniture, a map's solid parts or a closed room. Cell (i, j) is the
square of side `resolution` whose centre is ((j + 0.5) r, (i + 0.5) r): rows are y, columns x, as an image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from qnav.sim.config import ScenarioConfig
from qnav.sim.geometry import segment_distance
from qnav.sim.layouts import grid_of, wall_segments


@dataclass(frozen=True)
class Grid:
    free: Tensor  # (H, W) bool
    resolution: float
    inflation: float  # robot radius + clearance: how far every free cell's centre is from the walls

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.free.shape)

    def centres(self) -> Tensor:
        """(H, W, 2) world coordinates of the cell centres."""
        rows, cols = self.shape
        y = (torch.arange(rows, dtype=torch.float32, device=self.free.device) + 0.5) * self.resolution
        x = (torch.arange(cols, dtype=torch.float32, device=self.free.device) + 0.5) * self.resolution
        return torch.stack(torch.meshgrid(x, y, indexing="xy"), -1)

    def cell(self, points: Tensor) -> Tensor:
        """(..., 2) world points -> (..., 2) long (row, col), clamped into the grid."""
        rows, cols = self.shape
        col = (points[..., 0] / self.resolution).floor().long().clamp(0, cols - 1)
        row = (points[..., 1] / self.resolution).floor().long().clamp(0, rows - 1)
        return torch.stack([row, col], -1)

    def point(self, cells: Tensor) -> Tensor:
        """(..., 2) (row, col) -> (..., 2) world coordinates of the cell centres."""
        return torch.stack([cells[..., 1], cells[..., 0]], -1).float().add(0.5).mul(self.resolution)

    def nearest_free(self, cells: Tensor) -> Tensor:
        """Each (row, col) of (N, 2), or the nearest free cell to it (city-block distance, the first of a tie in
        row-major order) when it is occupied."""
        occupied = (~self.free[cells[:, 0], cells[:, 1]]).nonzero().squeeze(1)
        if not len(occupied):  # most calls (a robot's own cell, every tick): no search over the free cells
            return cells
        free = self.free.nonzero()  # (F, 2)
        distance = (cells[occupied, None, :] - free[None]).abs().sum(-1)
        return cells.index_put((occupied,), free[distance.argmin(-1)])


def occupancy_grid(
    scenario: ScenarioConfig, resolution: float = 5.0, clearance: float = 2.0, device: str | torch.device = "cpu"
) -> Grid:
    """The scenario's walls (the border included) on a grid, inflated by `robot_radius + clearance`."""
    if resolution <= 0:
        raise ValueError(f"resolution: must be > 0, got {resolution}")
    inflation = scenario.robot_radius + clearance
    segments = torch.tensor(wall_segments(scenario), dtype=torch.float32, device=device)
    rows, cols = math.ceil(scenario.height / resolution), math.ceil(scenario.width / resolution)
    empty = Grid(torch.zeros(rows, cols, dtype=torch.bool, device=device), resolution, inflation)
    centres = empty.centres()
    far = segment_distance(centres, segments[:, :2], segments[:, 2:] - segments[:, :2]) > inflation
    inside = (centres[..., 0] < scenario.width) & (centres[..., 1] < scenario.height)
    reachable = grid_of(scenario)
    if reachable is not None:
        blocked = reachable.blocked.to(device)
        row = (centres[..., 1] / reachable.cell).long().clamp(0, blocked.shape[0] - 1)
        col = (centres[..., 0] / reachable.cell).long().clamp(0, blocked.shape[1] - 1)
        inside &= ~blocked[row, col]
    return Grid(far & inside, resolution, inflation)

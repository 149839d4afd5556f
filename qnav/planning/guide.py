"""The guide in the loop: for each world, the next waypoint on the shortest path from the robot to its goal.

`Guide.update(world)` runs before each laser reading (the world calls it once attached, `World.attach`): worlds
whose goal changed get a new distance field, then each robot's waypoint is the cell within `lookahead` of it, in
its line of sight, that is geodesically nearest the goal (the goal itself once it is that close and visible).
With `beacon` on, the waypoint is what the world's laser shows as the target to reach (combination mode
`waypoint`); `direction` is the unit vector to it (modes `arbitration` and `follow`).

With `map_obstacles` (`planner.map_obstacles`) the map also learns what the laser senses, as a costmap's
obstacle layer does: each obstacle a ray reads is marked on the grid for the rest of the episode (the cells whose
centres are nearer it than touching plus `map_margin`), and the world's field is searched again with a toll on
entering a marked cell. That suits still obstacles; the marks of moving ones would linger where they were.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from torch import Tensor

from qnav.planning.grid import occupancy_grid
from qnav.planning.search import DistanceFields
from qnav.sim.geometry import segments_cross
from qnav.sim.layouts import wall_segments
from qnav.sim.sensing import sensed_centres


class Guide:
    def __init__(
        self,
        world,
        resolution: float = 10.0,
        lookahead: float = 40.0,
        beacon: bool = True,
        map_obstacles: bool = False,
        map_margin: float = 8.0,
    ) -> None:
        scenario = world.config
        if not world.goal_task:
            raise ValueError("a guide leads the robot to a goal: use a goal scenario (task: goal)")
        self.grid = occupancy_grid(scenario, resolution, device=world.device)
        self.fields = DistanceFields(self.grid)
        self.lookahead, self.beacon = lookahead, beacon
        walls = torch.tensor(wall_segments(scenario), dtype=torch.float32, device=world.device)
        self.wall_a, self.wall_b = walls[:, :2], walls[:, 2:]
        reach = math.ceil(lookahead / resolution)
        offsets = torch.stack(
            torch.meshgrid(torch.arange(-reach, reach + 1), torch.arange(-reach, reach + 1), indexing="ij"), -1
        ).reshape(-1, 2)
        self.offsets = offsets[(offsets.float() * resolution).norm(dim=-1) <= lookahead].to(world.device)
        self.around = offsets[offsets.abs().amax(-1) <= 1].to(world.device)  # the 3 x 3 cells around a cell
        b = world.num_worlds
        self.goal = torch.full((b, 2), float("nan"), device=world.device)
        self.field = torch.full((b, self.grid.free.numel()), float("inf"), device=world.device)
        self.waypoint = torch.zeros(b, 2, device=world.device)
        self.direction = torch.zeros(b, 2, device=world.device)
        self.position = torch.zeros(b, 2, device=world.device)
        self.velocity = torch.zeros(b, 2, device=world.device)
        self.map_obstacles = map_obstacles
        if map_obstacles:
            self.blocked = torch.zeros(b, self.grid.free.numel(), dtype=torch.bool, device=world.device)
            self.touch = world.config.robot_radius + world.config.object_radius + map_margin  # centres nearer: marked
            reach = math.ceil(self.touch / resolution) + 1
            disc = torch.stack(
                torch.meshgrid(torch.arange(-reach, reach + 1), torch.arange(-reach, reach + 1), indexing="ij"), -1
            ).reshape(-1, 2)
            self.disc = disc.to(world.device)
            graph = self.fields.graph.tocoo()
            self.edges = graph.row, graph.col, graph.data
            self.replans = 0  # how many fields were searched again around marks

    def path_distance(self, points: Tensor) -> Tensor:
        """Geodesic distance to the goal from (B, 2) points, one per world."""
        cells = self.grid.nearest_free(self.grid.cell(points))
        flat = cells[:, 0] * self.grid.shape[1] + cells[:, 1]
        return self.field.gather(1, flat[:, None])[:, 0]

    def geodesic(self, points: Tensor) -> Tensor:
        """Geodesic distance to the goal from (B, ..., 2) points, continuous in the point (what a local planner
        scores trajectories by): the least field value plus straight distance over the 3 x 3 cells around it.
        Inf where all nine are walls; a robot clear of the walls never sees through one (the cells the grid
        inflates are farther than the next cell's centre)."""
        b, rows, cols = points.shape[0], *self.grid.shape
        flat = points.reshape(b, -1, 1, 2)
        cells = self.grid.cell(flat) + self.around
        cells = torch.stack([cells[..., 0].clamp(0, rows - 1), cells[..., 1].clamp(0, cols - 1)], -1)
        field = self.field.gather(1, (cells[..., 0] * cols + cells[..., 1]).reshape(b, -1)).reshape(cells.shape[:-1])
        distance = field + (self.grid.point(cells) - flat).norm(dim=-1)
        return distance.amin(-1).reshape(points.shape[:-1])

    def update(self, world) -> None:
        changed = ~(world.goal == self.goal).all(-1)
        if bool(changed.any()):
            goal_cells = self.grid.nearest_free(self.grid.cell(world.goal[changed]))
            self.field[changed] = self.fields(goal_cells)
            self.goal[changed] = world.goal[changed]
            if self.map_obstacles:
                self.blocked[changed] = False  # a new episode: new obstacles
        if self.map_obstacles:
            self._mark(world, ~changed)
        pos = world.robot_pos
        rows, cols = self.grid.shape
        here = self.grid.nearest_free(self.grid.cell(pos))
        cand = here[:, None, :] + self.offsets[None]  # (B, M, 2)
        inside = (cand[..., 0] >= 0) & (cand[..., 0] < rows) & (cand[..., 1] >= 0) & (cand[..., 1] < cols)
        cand = torch.stack([cand[..., 0].clamp(0, rows - 1), cand[..., 1].clamp(0, cols - 1)], -1)
        flat = cand[..., 0] * cols + cand[..., 1]
        score = self.field.gather(1, flat)
        centres = self.grid.point(cand)
        visible = inside & torch.isfinite(score) & ~segments_cross(pos[:, None, :], centres, self.wall_a, self.wall_b)
        best = torch.where(visible, score, torch.full_like(score, float("inf"))).argmin(-1)
        waypoint = centres.gather(1, best[:, None, None].expand(-1, 1, 2))[:, 0]
        none_visible = ~visible.any(-1)
        waypoint = torch.where(none_visible[:, None], self.grid.point(here), waypoint)
        near_goal = (world.goal - pos).norm(dim=-1) <= self.lookahead
        goal_visible = near_goal & ~segments_cross(pos, world.goal, self.wall_a, self.wall_b)
        self.waypoint = torch.where(goal_visible[:, None], world.goal, waypoint)
        offset = self.waypoint - pos
        self.direction = offset / offset.norm(dim=-1, keepdim=True).clamp_min(1e-6)
        self.position, self.velocity = pos.clone(), world.robot_vel.clone()
        if self.beacon:
            world.beacon = self.waypoint

    def _mark(self, world, going_on: Tensor) -> None:
        """Marks the obstacles of the last reading (taken at `self.position`) in the worlds `going_on` and
        searches again the fields of those that gained a mark on a reachable cell."""
        laser, rows, cols = world.laser, *self.grid.shape
        k = laser.ray_dirs.shape[0]
        reading = world.obs[:, 2 : 5 * k : 5]  # obstacle range / max range per ray, 1 where none
        seen = (reading < 1) & going_on[:, None]
        if not bool(seen.any()):
            return
        centre = self.position[:, None, :] + sensed_centres(laser, reading)
        cells = self.grid.cell(centre)[:, :, None, :] + self.disc  # (B, K, D, 2)
        inside = (cells[..., 0] >= 0) & (cells[..., 0] < rows) & (cells[..., 1] >= 0) & (cells[..., 1] < cols)
        near = (self.grid.point(cells) - centre[:, :, None, :]).norm(dim=-1) < self.touch
        mark = seen[..., None] & inside & near
        flat = (cells[..., 0].clamp(0, rows - 1) * cols + cells[..., 1].clamp(0, cols - 1)).reshape(len(mark), -1)
        mark = mark.reshape(len(mark), -1)
        new = mark & ~self.blocked.gather(1, flat) & torch.isfinite(self.field.gather(1, flat))
        worlds = torch.arange(len(mark), device=mark.device)[:, None].expand_as(mark)
        self.blocked[worlds[mark], flat[mark]] = True  # (indices repeat: a scatter of mark could unset one)
        for b in new.any(-1).nonzero().flatten().tolist():
            self.field[b] = self._search(b)

    def _search(self, b: int) -> Tensor:
        """World b's field with a toll on each marked cell entered: longer than any way round (twice the grid's
        perimeter), so a path avoids the marks where it can, and a robot among them still has a way out."""
        rows, cols = self.grid.shape
        goal = self.grid.nearest_free(self.grid.cell(self.goal[b : b + 1]))[0].tolist()
        source, target, weight = self.edges
        toll = 4.0 * (rows + cols) * self.grid.resolution
        weight = weight + toll * self.blocked[b].cpu().numpy()[target]
        graph = csr_matrix((weight, (source, target)), (rows * cols,) * 2)
        self.replans += 1
        return torch.from_numpy(dijkstra(graph, indices=goal[0] * cols + goal[1]).astype(np.float32)).to(
            self.field.device
        )

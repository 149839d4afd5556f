"""Free positions by rejection sampling: robot starts, goals, object spawns and respawns (docs/world.md).

Free space is `reach` away from every wall, clear of the robot and, in a layout with a reachable grid
(`layouts.grid_of`), on one of its reachable cells; the WaterWorld rule (`boundary: clamp`) checks none of it, as
the demo does not.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from qnav.sim import geometry, native_tick
from qnav.sim.config import Boundary, ConfigError, ScenarioConfig
from qnav.sim.graphs import dynamic_batch
from qnav.sim.layouts import Pool, grid_of


@dataclass(frozen=True, eq=False)
class FreeSpace:
    """What decides where a scenario's robot, goal and objects may be placed: in one layout, or with a leading
    (P,) on `seg_a`, `seg_e` and `blocked` in a pool of P layouts (`layout_pool`) indexed per world."""

    width: float
    height: float
    seg_a: Tensor  # (S, 2) wall starts
    seg_e: Tensor  # (S, 2) wall end - start
    inner_a: Tensor  # (S - 4, 2) starts of the walls inside the border box (a goal lies behind one)
    inner_b: Tensor  # (S - 4, 2) their ends
    clamp: bool  # the WaterWorld rule: every point is free
    robot_radius: float
    robot_reach: float  # a robot's or goal's centre keeps this far from walls: robot_radius + spawn_margin
    object_reach: float  # an object's likewise: object_radius + spawn_margin
    goal_min_distance: float
    goal_behind_wall: bool
    blocked: Tensor | None  # (rows, cols) bool: cells outside the reachable free space (None: no such grid)
    cell: float  # the grid's cell side in world units

    @classmethod
    def of(cls, config: ScenarioConfig, segments: Tensor, pool: Pool | None = None) -> FreeSpace:
        """`segments` (S, 4), or (P, S, 4) with the `pool` they come from."""
        c = config
        inner = segments[..., 4:, :]  # the border box comes first
        grid = pool if pool is not None else grid_of(c)
        return cls(
            width=c.width,
            height=c.height,
            seg_a=segments[..., :2].contiguous(),
            seg_e=(segments[..., 2:] - segments[..., :2]).contiguous(),
            inner_a=inner[..., :2].contiguous(),
            inner_b=inner[..., 2:].contiguous(),
            clamp=c.boundary is Boundary.clamp,
            robot_radius=c.robot_radius,
            robot_reach=c.robot_radius + c.spawn_margin,
            object_reach=c.object_radius + c.spawn_margin,
            goal_min_distance=c.goal_min_distance,
            goal_behind_wall=c.goal_behind_wall,
            blocked=None if grid is None else grid.blocked.to(segments.device),
            cell=0.0 if grid is None else grid.cell,
        )


def on_reachable_cells(space: FreeSpace, px: Tensor, py: Tensor, layout: Tensor | None = None) -> Tensor:
    """Whether the points (x, y) lie on reachable cells of the layout's grid (points (n, M) of the pool's
    layouts `layout` (n,))."""
    rows, cols = space.blocked.shape[-2:]
    row = (py / space.cell).long().clamp(0, rows - 1)
    col = (px / space.cell).long().clamp(0, cols - 1)
    return ~(space.blocked[row, col] if layout is None else space.blocked[layout[:, None], row, col])


def at_least(fast: Tensor, bound: float, exact) -> tuple[Tensor, Tensor | None]:
    """`exact() >= bound` read from `fast` (equal to `exact()` up to float32 rounding, well below 1e-3),
    unless some value lies within 2e-3 of the bound: then `exact()` decides (the very same answers), or,
    when `exact` is None, the second value (a 0-dim bool, else None) says so."""
    close = ((fast - bound).abs() < 2e-3).any()
    if exact is None:
        return fast >= bound, close
    return (exact() if bool(close) else fast) >= bound, None


def is_free(
    space: FreeSpace, points: Tensor, reach: float, robot: Tensor | None, exact: bool = True, layout=None
) -> tuple[Tensor, Tensor | None]:
    """Whether `points` (n, M, 2) are free: `reach` away from every wall and clear of the robot; `layout` (n,)
    the pool's layout of each row (`layout_pool`).

    `robot` is (n, 2), or (n, P, 2) robot-sized places to keep clear (the goal task adds the goal). Returns
    (free, close): without `exact`, `close` (0-dim bool) says whether some answer came within float32
    rounding of its bound (see `at_least`); with it, the answers are exact and `close` is None."""
    if space.clamp:
        free = torch.ones(points.shape[:-1], dtype=torch.bool, device=points.device)
        return free, None if exact else points.new_zeros((), dtype=torch.bool)
    px, py = points[..., 0], points[..., 1]
    seg_a, seg_e = space.seg_a, space.seg_e
    if layout is not None:
        seg_a, seg_e = seg_a[layout][:, None], seg_e[layout][:, None]  # (n, 1, S, 2)
    wall = geometry.segment_distance_xy(px, py, seg_a, seg_e)
    ok, close = at_least(wall, reach, (lambda: geometry.segment_distance(points, seg_a, seg_e)) if exact else None)
    if space.blocked is not None:
        ok = ok & on_reachable_cells(space, px, py, layout)
    if robot is not None:
        places = robot if robot.dim() == 3 else robot[:, None, :]
        dx, dy = px[:, :, None] - places[:, None, :, 0], py[:, :, None] - places[:, None, :, 1]
        gap = (dx * dx + dy * dy).amin(-1).sqrt()
        exact_gap = lambda: torch.linalg.vector_norm(points[:, :, None, :] - places[:, None], dim=-1).amin(-1)
        clear, near = at_least(gap, space.robot_radius + reach, exact_gap if exact else None)
        ok = ok & clear
        close = None if exact else close | near
    return ok, close


def free_pick(
    space: FreeSpace,
    unit: Tensor,
    lo: Tensor,
    span: Tensor,
    reach: float,
    robot: Tensor | None,
    exact: bool = False,
    layout: Tensor | None = None,
):
    """One round of rejection sampling: candidates `lo + unit * span` (n, count, tries, 2), each position's first
    free one (n, count, 2), whether it has one (n, count), and `close` (see `is_free`)."""
    n, count, tries = unit.shape[:3]
    cand = lo + unit * span
    ok, close = is_free(space, cand.reshape(n, count * tries, 2), reach, robot, exact, layout)
    ok = ok.reshape(n, count, tries)
    first = ok.to(torch.uint8).argmax(dim=-1)  # the first free candidate of each position
    pick = torch.gather(cand, 2, first[..., None, None].expand(n, count, 1, 2)).squeeze(2)
    return pick, ok.any(dim=-1), close


class Spawner:
    """Free positions drawn from a world's generator.

    `pick_graph` is `free_pick` compiled on float32 distances with its batch dimension dynamic (one graph for
    any number of worlds or respawns); a round where a distance lies within float32 rounding of its bound is
    redone eagerly, so the answers are always the exact ones. Without it every round runs eagerly, exactly.
    """

    def __init__(self, space: FreeSpace, generator: torch.Generator, pick_graph=None) -> None:
        self.space, self.generator, self.pick_graph = space, generator, pick_graph
        self.device = space.seg_a.device
        self._boxes: dict[float, tuple[Tensor, Tensor]] = {}
        # with the graph, on the CPU: the rounds by the C kernel (no graph call's cost)
        native = pick_graph is not None and self.device.type == "cpu" and native_tick.load() is not None
        self.native = native_tick.Pick(space) if native else None

    def uniform(self, *shape: int) -> Tensor:
        return torch.rand(*shape, generator=self.generator, device=self.device)

    def box(self, reach: float) -> tuple[Tensor, Tensor]:
        """(lo, hi - lo) of the box of centres `reach` inside the world, made once per reach."""
        box = self._boxes.get(reach)
        if box is None:
            lo = torch.tensor([reach, reach], device=self.device)
            hi = torch.tensor([self.space.width - reach, self.space.height - reach], device=self.device)
            box = self._boxes[reach] = (lo, hi - lo)
        return box

    def free(
        self, n: int, count: int, reach: float, robot: Tensor | None, tries: int = 4, layout: Tensor | None = None
    ) -> Tensor:
        """`count` free positions in each of `n` worlds (of the pool's layouts `layout` (n,), if given): `tries`
        candidates per position at once, the first free one taken, the rare remainder drawn again until every
        position is free."""
        if self.native is not None:
            return self._free_native(n, count, reach, robot, tries, layout)
        out = todo = None
        for _ in range(250):
            pick, found = self._pick(self.uniform(n, count, tries, 2), *self.box(reach), reach, robot, layout)
            if out is None:  # the first round: its picks stand where found, the rest are drawn again
                out, todo = pick, ~found
            else:
                found &= todo
                out = torch.where(found[..., None], pick, out)
                todo &= ~found
            if not todo.any():
                return out
        raise ConfigError("spawn: no free position found in 1000 tries; the layout leaves too little free space")

    def _free_native(
        self, n: int, count: int, reach: float, robot: Tensor | None, tries: int, layout: Tensor | None
    ) -> Tensor:
        """`free` by the C kernel's rounds (`native_tick.Pick`): the same draws and answers, merged in place; the
        positions of a round too close to call in float32 are done exactly, eagerly, as `_pick` does."""
        out = torch.empty(n, count, 2)
        todo = torch.empty(n, count, dtype=torch.uint8)
        places = None if robot is None else (robot if robot.dim() == 3 else robot[:, None, :]).contiguous()
        lo, span = self.box(reach)
        for round in range(250):
            unit = self.uniform(n, count, tries, 2)
            left, close = self.native.round(unit, lo, span, reach, places, round == 0, out, todo, layout)
            if len(close):  # a clearance within float32 rounding of its bound: these positions exactly
                world = close // count
                pick, found = free_pick(
                    self.space,
                    unit.reshape(n * count, 1, tries, 2)[close],
                    lo,
                    span,
                    reach,
                    None if places is None else places[world],
                    exact=True,
                    layout=None if layout is None else layout[world],
                )[:2]
                pick, found = pick[:, 0], found[:, 0]
                flat_out, flat_todo = out.view(-1, 2), todo.view(-1)
                if round > 0:  # a later round settles only what is still to place, where it found a place
                    found &= flat_todo[close].bool()
                    pick = torch.where(found[:, None], pick, flat_out[close])
                flat_out[close] = pick
                flat_todo[close] = (~found).to(torch.uint8) if round == 0 else flat_todo[close] & ~found
                left += int(flat_todo[close].sum())
            if left == 0:
                return out
        raise ConfigError("spawn: no free position found in 1000 tries; the layout leaves too little free space")

    def goal(self, robot: Tensor, tries: int = 16) -> Tensor:
        """A goal per start (n, 2): free, `goal_min_distance` away and, when `goal_behind_wall` and the layout
        has inner walls, out of the start's line of sight (so the way leads around a wall, through a doorway)."""
        space = self.space
        n = robot.shape[0]
        out, todo = robot.clone(), torch.ones(n, dtype=torch.bool, device=self.device)
        lo, span = self.box(space.robot_reach)
        for _ in range(250):
            cand = lo + self.uniform(n, tries, 2) * span
            ok, _ = is_free(space, cand, space.robot_reach, None)
            ok &= torch.linalg.vector_norm(cand - robot[:, None], dim=-1) >= space.goal_min_distance
            if space.goal_behind_wall and len(space.inner_a):
                ok &= geometry.segments_cross(robot[:, None].expand_as(cand), cand, space.inner_a, space.inner_b)
            first = ok.to(torch.uint8).argmax(-1)
            found = ok.any(-1) & todo
            out = torch.where(found[:, None], cand[torch.arange(n, device=self.device), first], out)
            todo &= ~found
            if not todo.any():
                return out
        raise ConfigError("goal_min_distance: no goal found that far from the start in 4000 tries")

    def _pick(self, unit: Tensor, lo: Tensor, span: Tensor, reach: float, robot: Tensor | None, layout=None):
        if self.pick_graph is not None:
            n = unit.shape[0]
            unit_, robot_, layout_ = dynamic_batch(unit, robot, layout)
            pick, found, close = self.pick_graph(unit_, lo, span, reach, robot_, False, layout_)
            if not bool(close):
                return pick[:n], found[:n]
        return free_pick(self.space, unit, lo, span, reach, robot, exact=True, layout=layout)[:2]

"""Wall layouts as segments [x1, y1, x2, y2] in world units, where their free space lies, and how many objects
it holds (docs/world.md, Layouts).

`open`, `office` and `custom` are the paper's: their segments alone decide where things may be placed. The other
layouts (the presets `corridor`, `open_plan` and `warehouse`, `procedural` and `map`) also carry a grid of the
cells the robot can reach (`Plan.blocked` marks the rest), so nothing spawns inside furniture, in a closed room or
inside the solid parts of a map, and their free area is measured on that grid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import StrEnum
from functools import lru_cache
from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F
from torch import Tensor

from qnav.sim import floorplan, maps

if TYPE_CHECKING:  # for annotations only: the config imports this module
    from qnav.sim.config import ScenarioConfig

RASTER = 5.0  # world units per grid cell for the layouts made of segments (a map keeps its own cells)


class Layout(StrEnum):
    open = "open"
    office = "office"
    custom = "custom"
    corridor = "corridor"  # a corridor through the middle, rooms with doorways on both sides
    open_plan = "open_plan"  # an open office: rows of desks
    warehouse = "warehouse"  # rows of shelves with aisles between them and cross aisles at both ends
    procedural = "procedural"  # a floor plan drawn from `layout_seed` (qnav.sim.floorplan)
    map = "map"  # a map file: a ROS map_server map or a segment file (qnav.sim.maps)


GRID_LAYOUTS = frozenset(Layout) - {Layout.open, Layout.office, Layout.custom}


def box(x: float, y: float, w: float, h: float, open_left: bool = False) -> list[list[float]]:
    """A rectangle as top, right, bottom, left segments (the demo's util_add_box order)."""
    sides = [[x, y, x + w, y], [x + w, y, x + w, y + h], [x + w, y + h, x, y + h], [x, y + h, x, y]]
    return sides[:3] if open_left else sides


OFFICE_ROOMS = box(100, 100, 200, 300, open_left=True) + box(400, 100, 200, 300, open_left=True)


def corridor_rooms(width: float, height: float) -> list[list[float]]:
    """A 100 px corridor along the middle; on each side rooms about 175 px wide, each with a 60 px doorway in
    its middle onto the corridor."""
    top, bottom = height / 2 - 50, height / 2 + 50
    count = max(1, int(width // 175))
    room = width / count
    walls = []
    for k in range(count):
        x0, x1 = k * room, (k + 1) * room
        door0, door1 = (x0 + x1) / 2 - 30, (x0 + x1) / 2 + 30
        walls += [
            [x0, top, door0, top],
            [door1, top, x1, top],
            [x0, bottom, door0, bottom],
            [door1, bottom, x1, bottom],
        ]
        if k:
            walls += [[x0, 0.0, x0, top], [x0, bottom, x0, height]]
    return walls


def open_plan(width: float, height: float) -> list[list[float]]:
    """Desks (closed 60 x 30 boxes) in pairs back to back, on a 150 x 120 px pitch from an 80 px margin."""
    walls = []
    x = 80.0
    while x + 60 <= width - 80:
        y = 80.0
        while y + 60 <= height - 80:
            walls += [*box(x, y, 60, 60), [x, y + 30, x + 60, y + 30]]  # the pair shares its middle side
            y += 120
        x += 150
    return walls


def warehouse(width: float, height: float) -> list[list[float]]:
    """Shelves (closed boxes 30 px deep) running down the world, 80 px aisles between them, 90 px cross aisles
    at the top and bottom."""
    walls, x = [], 90.0
    while x + 30 <= width - 90:
        walls += box(x, 90, 30, height - 180)
        x += 110
    return walls


def inner_walls(config: ScenarioConfig) -> list[list[float]]:
    """The layout's segments inside the border box."""
    c, layout = config, config.layout
    if layout is Layout.open:
        return []
    if layout is Layout.office:
        return [list(seg) for seg in OFFICE_ROOMS]
    if layout is Layout.custom:
        return [list(map(float, seg)) for seg in c.walls]
    if layout is Layout.corridor:
        return corridor_rooms(c.width, c.height)
    if layout is Layout.open_plan:
        return open_plan(c.width, c.height)
    if layout is Layout.warehouse:
        return warehouse(c.width, c.height)
    if layout is Layout.procedural:
        f = c.floorplan
        return [
            list(seg)
            for seg in floorplan.generate(
                c.width, c.height, c.layout_seed, f.room_min, f.corridor_width, f.door_width, f.clutter, f.clutter_size
            )
        ]
    return [list(seg) for seg in maps.load(c.map, c.map_scale, c.map_tolerance).segments]


def wall_segments(config: ScenarioConfig) -> list[list[float]]:
    """All segments of the scenario's layout, the border box first."""
    return box(0.0, 0.0, config.width, config.height) + inner_walls(config)


# a padding segment, 1 unit long, this far outside the world: no ray reaches it, it touches no circle and leaves
# every spawn free, so a pool's plans of fewer segments need no mask
PADDING = (-1.0e4, -1.0e4, -1.0e4 + 1.0, -1.0e4)


@dataclass(frozen=True, eq=False)
class Pool:
    """The plans of `layout_pool`: `segments` (P, S, 4) each plan's walls padded to the most of any with
    `PADDING`, and `blocked` (P, rows, cols) their reachable grids' blocked cells."""

    segments: Tensor
    blocked: Tensor
    cell: float


def layout_pool(config: ScenarioConfig) -> Pool:
    """The `layout_pool` procedural plans of seeds `layout_seed`, `layout_seed` + 1, ...; each is checked as a
    scenario of its own (its free space holds the objects)."""
    walls, grids = [], []
    for i in range(config.layout_pool):
        plan = replace(config, layout_seed=config.layout_seed + i, layout_pool=0)  # validated as a scenario
        walls.append(wall_segments(plan))
        grids.append(grid_of(plan))
    most = max(len(w) for w in walls)
    segments = torch.tensor([w + [list(PADDING)] * (most - len(w)) for w in walls], dtype=torch.float32)
    return Pool(segments, torch.stack([g.blocked for g in grids]), grids[0].cell)


def wall_length(config: ScenarioConfig) -> float:
    return sum(math.hypot(x2 - x1, y2 - y1) for x1, y1, x2, y2 in wall_segments(config))


# --------------------------------------------------------------------------------------- the reachable grid
@dataclass(frozen=True, eq=False)
class Grid:
    """Where a grid layout's free space lies: `blocked` (rows, cols) marks every cell that is a wall, or that the
    robot cannot reach from the layout's largest free region; a cell is `cell` world units wide."""

    blocked: Tensor
    cell: float
    walls: Tensor  # (rows, cols) bool: the cells the walls (or the map's occupied and unknown cells) cover
    areas: dict[float, float] = field(default_factory=dict)  # `free_area` by reach, measured once


def rasterise_segments(segments: list[list[float]], rows: int, cols: int, cell: float) -> Tensor:
    """The cells (rows, cols) that the segments pass through, sampled every quarter cell along each."""
    walls = torch.zeros(rows, cols, dtype=torch.bool)
    for x1, y1, x2, y2 in segments:
        n = int(math.hypot(x2 - x1, y2 - y1) / (cell / 4)) + 2
        t = torch.linspace(0, 1, n, dtype=torch.float64)
        col = ((x1 + t * (x2 - x1)) / cell).floor().long().clamp(0, cols - 1)
        row = ((y1 + t * (y2 - y1)) / cell).floor().long().clamp(0, rows - 1)
        walls[row, col] = True
    return walls


def near(walls: Tensor, radius_cells: float) -> Tensor:
    """Cells whose centre lies within `radius_cells` (centre to centre) of a wall cell, the cells just outside
    the grid counting as walls (the world's edge)."""
    k = max(math.floor(radius_cells), 1)
    offsets = torch.arange(-k, k + 1, dtype=torch.float32)
    disc = ((offsets[:, None] ** 2 + offsets[None, :] ** 2) <= radius_cells**2).float()
    edged = F.pad(walls.float()[None, None], (1, 1, 1, 1), value=1.0)
    hits = F.conv2d(edged, disc[None, None], padding=k)[0, 0, 1:-1, 1:-1]
    return hits > 0


def largest_region(free: Tensor) -> Tensor:
    """The largest 4-connected region of `free` (rows, cols): a union-find over each row's runs of free cells."""
    parent: list[int] = []
    sizes: list[int] = []

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    runs_by_row: list[list[tuple[int, int, int]]] = []
    previous: list[tuple[int, int, int]] = []
    for line in free.tolist():
        current = []
        for start, end in maps.runs(line):
            index = len(parent)
            parent.append(index)
            sizes.append(end - start)
            for other_start, other_end, other in previous:  # runs of the row above that share a column
                if other_start < end and start < other_end:
                    a, b = root(index), root(other)
                    if a != b:
                        parent[b] = a
                        sizes[a] += sizes[b]
            current.append((start, end, index))
        runs_by_row.append(current)
        previous = current
    region = torch.zeros_like(free)
    if not parent:
        return region
    biggest = max(range(len(parent)), key=lambda i: sizes[i] if parent[i] == i else -1)
    for r, current in enumerate(runs_by_row):
        for start, end, index in current:
            if root(index) == biggest:
                region[r, start:end] = True
    return region


def grid_of(config: ScenarioConfig) -> Grid | None:
    """The reachable grid of a grid layout (None for `open`, `office` and `custom`), made once per layout."""
    c = config
    if c.layout not in GRID_LAYOUTS:
        return None
    source = None
    if c.layout is Layout.map:
        source = maps.resolve(c.map)
        source = (str(source), source.stat().st_mtime_ns)
    key = (c.layout, c.width, c.height, c.layout_seed, repr(c.floorplan), source, c.map_scale, c.robot_radius)
    return _grid(key, config)


_grids: dict[tuple, Grid] = {}


def _grid(key: tuple, config: ScenarioConfig) -> Grid:
    """`grid_of` for the layout `key` names: the reachable cells, grown back to the walls."""
    if key in _grids:
        return _grids[key]
    c = config
    loaded = maps.load(c.map, c.map_scale, c.map_tolerance) if c.layout is Layout.map else None
    if loaded is not None and loaded.blocked is not None:
        walls, cell = loaded.blocked, loaded.cell
    else:
        cell = RASTER
        rows, cols = math.ceil(c.height / cell), math.ceil(c.width / cell)
        walls = rasterise_segments(wall_segments(c), rows, cols, cell)
    # the cells whose centre keeps the robot's radius (and half a cell) from a wall cell: the robot's free space,
    # whose largest region is the reachable one
    reachable = largest_region(~near(walls, c.robot_radius / cell + 0.5))
    grow = math.ceil(c.robot_radius / cell) + 2  # back out to the walls, through free cells only
    cross = torch.tensor([[0.0, 1.0, 0.0], [1.0, 1.0, 1.0], [0.0, 1.0, 0.0]])[None, None]
    for _ in range(grow):
        reachable = (F.conv2d(reachable.float()[None, None], cross, padding=1)[0, 0] > 0) & ~walls
    if len(_grids) > 32:  # bounded: a process that builds many plans (a sweep over seeds) keeps the latest
        _grids.clear()
    _grids[key] = grid = Grid(blocked=~reachable, cell=cell, walls=walls)
    return grid


def free_area(config: ScenarioConfig) -> float:
    """The area where an object's centre may spawn (`object_radius + spawn_margin` from the walls), in world
    units squared: on the reachable grid for a grid layout, else the world less a band along each wall."""
    reach = config.object_radius + config.spawn_margin
    grid = grid_of(config)
    if grid is None:
        return config.width * config.height - wall_length(config) * 2 * reach
    if reach not in grid.areas:
        spawnable = ~grid.blocked & ~near(grid.walls, reach / grid.cell)
        grid.areas[reach] = float(spawnable.sum()) * grid.cell**2
    return grid.areas[reach]


def measured_free_area(config: ScenarioConfig) -> float:
    """`free_area` as the grid measures it, for every layout (the paper's too, whose `free_area` is a formula):
    what `object_counts: free_area` compares."""
    if config.layout in GRID_LAYOUTS:
        return free_area(config)
    segments = tuple(tuple(seg) for seg in wall_segments(config))
    return segments_free_area(segments, config.width, config.height, config.object_radius + config.spawn_margin)


@lru_cache(maxsize=64)
def segments_free_area(segments: tuple, width: float, height: float, reach: float) -> float:
    """The area of the grid cells `reach` clear of the segments' cells, in world units squared."""
    walls = rasterise_segments(list(segments), math.ceil(height / RASTER), math.ceil(width / RASTER), RASTER)
    return float((~near(walls, reach / RASTER)).sum()) * RASTER**2


def office_free_area(reach: float) -> float:
    """The free area of the presets' 700 x 500 office, as `measured_free_area` measures it."""
    segments = tuple(tuple(seg) for seg in box(0.0, 0.0, 700.0, 500.0) + OFFICE_ROOMS)
    return segments_free_area(segments, 700.0, 500.0, reach)


def object_capacity(config: ScenarioConfig) -> int:
    """Most objects the free space holds: their footprints may cover at most half of it."""
    reach = config.object_radius + config.spawn_margin
    footprint = math.pi * reach**2
    return max(0, int(0.5 * free_area(config) / footprint))

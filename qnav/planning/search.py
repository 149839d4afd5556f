"""Global planning on the occupancy grid: A* for one path, Dijkstra distance fields for many worlds at once.

Both search the same 8-connected graph: a move costs its length, and a diagonal move needs both cells beside it
free (no cutting a wall's corner). A distance field (geodesic distance from every cell to one goal) answers
"which way now?" for any pose at the cost of a lookup, which is what a batch of worlds stepping together needs.
"""

from __future__ import annotations

import heapq
import math

import numpy as np
import torch
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from torch import Tensor

from qnav.planning.grid import Grid
from qnav.sim.geometry import segments_cross

MOVES = [(-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1)]


def _neighbours(free: np.ndarray, row: int, col: int):
    rows, cols = free.shape
    for dr, dc in MOVES:
        r, c = row + dr, col + dc
        if not (0 <= r < rows and 0 <= c < cols and free[r, c]):
            continue
        if dr and dc and not (free[row + dr, col] and free[row, col + dc]):
            continue  # no corner cutting
        yield r, c, math.sqrt(2.0) if dr and dc else 1.0


def astar(grid: Grid, start: Tensor, goal: Tensor) -> Tensor | None:
    """The shortest grid path from world point `start` to `goal` as (N, 2) world points (cell centres, the exact
    start and goal at its ends), or None when none exists. Points in occupied cells start from the nearest free one."""
    free = grid.free.cpu().numpy()
    begin, end = (tuple(map(int, c)) for c in grid.nearest_free(grid.cell(torch.stack([start, goal]))))
    octile = lambda r, c: (
        max(abs(r - end[0]), abs(c - end[1])) + (math.sqrt(2) - 1) * min(abs(r - end[0]), abs(c - end[1]))
    )
    frontier = [(octile(*begin), 0.0, begin)]
    came_from: dict[tuple[int, int], tuple[int, int] | None] = {begin: None}
    cost = {begin: 0.0}
    while frontier:
        _, so_far, current = heapq.heappop(frontier)
        if current == end:
            break
        if so_far > cost[current]:
            continue
        for r, c, step in _neighbours(free, *current):
            new = so_far + step
            if new < cost.get((r, c), math.inf):
                cost[(r, c)], came_from[(r, c)] = new, current
                heapq.heappush(frontier, (new + octile(r, c), new, (r, c)))
    if end not in came_from:
        return None
    cells, node = [], end
    while node is not None:
        cells.append(node)
        node = came_from[node]
    points = grid.point(torch.tensor(cells[::-1], device=grid.free.device))
    return torch.cat([start[None], points[1:-1], goal[None]]) if len(points) > 1 else torch.stack([start, goal])


def path_length(path: Tensor) -> float:
    return float(torch.linalg.vector_norm(path[1:] - path[:-1], dim=-1).sum())


class DistanceFields:
    """Geodesic distance (world units) from every cell to a goal cell, by Dijkstra over the grid graph; cached
    per goal cell, since worlds that reset draw goals from the same few thousand cells."""

    def __init__(self, grid: Grid, cache_size: int = 4096) -> None:
        self.grid, self.cache_size = grid, cache_size
        free = grid.free.cpu().numpy()
        rows, cols = free.shape
        index = np.arange(rows * cols).reshape(rows, cols)
        sources, targets, weights = [], [], []
        for dr, dc in MOVES:
            r0, r1 = max(0, -dr), rows - max(0, dr)
            c0, c1 = max(0, -dc), cols - max(0, dc)
            ok = free[r0:r1, c0:c1] & free[r0 + dr : r1 + dr, c0 + dc : c1 + dc]
            if dr and dc:  # both orthogonal neighbours free
                ok &= free[r0 + dr : r1 + dr, c0:c1] & free[r0:r1, c0 + dc : c1 + dc]
            sources.append(index[r0:r1, c0:c1][ok])
            targets.append(index[r0 + dr : r1 + dr, c0 + dc : c1 + dc][ok])
            weights.append(np.full(int(ok.sum()), grid.resolution * (math.sqrt(2) if dr and dc else 1.0)))
        n = rows * cols
        self.graph = csr_matrix((np.concatenate(weights), (np.concatenate(sources), np.concatenate(targets))), (n, n))
        self.cache: dict[int, Tensor] = {}

    def __call__(self, goal_cells: Tensor) -> Tensor:
        """(K, 2) (row, col) goal cells -> (K, H * W) float32 distances (inf where unreachable or occupied)."""
        cols = self.grid.shape[1]
        flat = (goal_cells[:, 0] * cols + goal_cells[:, 1]).tolist()
        missing = sorted({i for i in flat if i not in self.cache})
        if len(self.cache) + len(missing) > self.cache_size:
            self.cache.clear()
        if missing:
            fields = torch.from_numpy(dijkstra(self.graph, indices=missing).astype(np.float32))
            for i, field in zip(missing, fields, strict=True):
                self.cache[i] = field.to(self.grid.free.device)
        return torch.stack([self.cache[i] for i in flat])


class GeodesicLength:
    """The length of the shortest way from start points to goals for a disc of radius `clearance` among the walls:
    a visibility graph over points around each wall's ends (a polygon of `sides` sides circumscribing the disc the
    path wraps around there), searched by Dijkstra. Exact up to that polygon: around a corner it adds at most
    `1 / cos(pi / sides) - 1` of the arc (8% of a few px at 8 sides). A start or goal closer to a wall than
    `clearance` may keep its own clearance on its segments. Inf where no way connects them.

    No grid: unlike the distance fields, this is the any-angle length, the reference a path length is held to."""

    def __init__(self, walls: Tensor | np.ndarray, clearance: float, sides: int = 8) -> None:
        """`walls`: (S, 4) segments x1, y1, x2, y2 (`qnav.sim.layouts.wall_segments`, the border included)."""
        walls = np.asarray(walls, dtype=np.float64).reshape(-1, 4)
        self.wall_a, self.wall_b, self.clearance = walls[:, :2], walls[:, 2:], float(clearance)
        ends = np.unique(np.concatenate([self.wall_a, self.wall_b]), axis=0)
        angles = 2 * math.pi * (np.arange(sides) + 0.5) / sides
        radius = self.clearance / math.cos(math.pi / sides) * (1 + 1e-6)
        ring = radius * np.stack([np.cos(angles), np.sin(angles)], -1)
        nodes = (ends[:, None, :] + ring[None]).reshape(-1, 2)
        self.nodes = nodes[self._wall_distance(nodes) >= self.clearance]
        n = len(self.nodes)
        i, j = np.triu_indices(n, 1)
        seen = self._clear(self.nodes[i], self.nodes[j], self.clearance)
        length = np.linalg.norm(self.nodes[i] - self.nodes[j], axis=-1)
        self.between = np.full((n, n), np.inf)
        self.between[i[seen], j[seen]] = self.between[j[seen], i[seen]] = length[seen]

    def __call__(self, starts: Tensor, goals: Tensor) -> Tensor:
        """(K, 2) world points, (K, 2) goals -> (K,) float32 lengths in world units."""
        pairs = zip(starts.cpu().double().numpy(), goals.cpu().double().numpy(), strict=True)
        lengths = [self._one(start, goal) for start, goal in pairs]
        return torch.tensor(lengths, dtype=torch.float32, device=starts.device)

    def _one(self, start: np.ndarray, goal: np.ndarray) -> float:
        ends = np.stack([start, goal])
        need = np.minimum(self.clearance, self._wall_distance(ends))  # what each end's segments must keep
        if self._clear(start[None], goal[None], need.min())[0]:
            return float(np.linalg.norm(goal - start))
        n = len(self.nodes)
        graph = np.full((n + 2, n + 2), np.inf)
        graph[:n, :n] = self.between
        for k, (point, keep) in enumerate(zip(ends, need, strict=True)):
            seen = self._clear(np.broadcast_to(point, self.nodes.shape), self.nodes, keep)
            graph[n + k, :n] = graph[:n, n + k] = np.where(seen, np.linalg.norm(self.nodes - point, axis=-1), np.inf)
        graph[~np.isfinite(graph)] = 0  # csgraph: 0 is no edge
        return float(dijkstra(csr_matrix(graph), indices=n)[n + 1])

    def _wall_distance(self, points: np.ndarray) -> np.ndarray:
        return _gap(points[:, None], self.wall_a, self.wall_b).min(-1)

    def _clear(self, p: np.ndarray, q: np.ndarray, keep: float) -> np.ndarray:
        """Whether each segment p-q ((M, 2) each) stays `keep` from every wall: it crosses none, and the nearest
        points of two segments that do not cross include an end of one of them."""
        walls = tuple(torch.from_numpy(w) for w in (self.wall_a, self.wall_b))
        crosses = segments_cross(torch.from_numpy(np.ascontiguousarray(p)), torch.from_numpy(q), *walls).numpy()
        ends_near = np.minimum(self._wall_distance(p), self._wall_distance(q))
        wall_ends = np.concatenate([self.wall_a, self.wall_b])
        walls_near = _gap(wall_ends, p[:, None], q[:, None]).min(-1)
        return ~crosses & (np.minimum(ends_near, walls_near) >= keep - 1e-9)


def _gap(points: np.ndarray, seg_a: np.ndarray, seg_b: np.ndarray) -> np.ndarray:
    """Distance from points to segments seg_a-seg_b, all (..., 2) and broadcast together -> (...)."""
    e, rel = seg_b - seg_a, points - seg_a
    t = np.clip((rel * e).sum(-1) / np.maximum((e * e).sum(-1), 1e-12), 0, 1)
    return np.linalg.norm(rel - t[..., None] * e, axis=-1)

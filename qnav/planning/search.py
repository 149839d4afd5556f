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

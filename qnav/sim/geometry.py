"""Batched 2D geometry: ray casting against segments and circles, circle-segment contact.

Pure tensor functions with no data-dependent shapes, so `torch.compile` can fuse them. Shapes: B worlds,
K rays, N circles, S segments. "No hit" is `inf`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import partial

import torch
from torch import Tensor

INF = float("inf")


def cast_segments(origin: Tensor, dirs: Tensor, max_range: float, seg_a: Tensor, seg_e: Tensor, strict: bool) -> Tensor:
    """Distance along each ray to the nearest segment, (B, K).

    origin (B, 2), dirs (K, 2) unit vectors, seg_a (S, 2) start points, seg_e (S, 2) = end - start, or (B, S, 2)
    each: every world's own segments (`layout_pool`).
    `strict` is the demo's line_intersect (0 < ua < 1 and 0 < ub < 1); otherwise a hit needs 0 < t <= range
    and 0 <= s <= 1, so rays through a shared corner cannot slip between two segments.
    """
    ux, uy = dirs[:, 0, None], dirs[:, 1, None]  # (K, 1)
    ex, ey = seg_e[..., 0].unsqueeze(-2), seg_e[..., 1].unsqueeze(-2)  # (1, S) or (B, 1, S)
    denom = ux * ey - uy * ex  # (K, S) or (B, K, S)
    inv = 1.0 / denom  # products by it: the same float ops as the compiled loops and `qnav.sim.native`
    rx = (seg_a[..., 0] - origin[:, 0, None])[:, None, :]  # (B, 1, S)
    ry = (seg_a[..., 1] - origin[:, 1, None])[:, None, :]
    t = (rx * ey - ry * ex) * inv  # (B, K, S)
    s = (rx * uy - ry * ux) * inv
    if strict:
        ok = (t > 0) & (t < max_range) & (s > 0) & (s < 1)
    else:
        ok = (t > 0) & (t <= max_range) & (s >= 0) & (s <= 1)
    return torch.where(ok & (denom != 0), t, INF).amin(dim=-1)


def cast_segments_unrolled(
    ox: Tensor, oy: Tensor, ux: Tensor, uy: Tensor, max_range: float, seg: Tensor, inv_denom: Tensor, strict: bool
) -> Tensor:
    """`cast_segments` as a loop over the segments with a running minimum: (B, K), for `torch.compile`.

    ox, oy (B, 1) the origins, ux, uy (K,) the rays, seg (S, 4) rows of start x, y and end - start x, y (a
    tensor, so any layout plugs in), inv_denom (S, K) 1 / (u x e) per segment and ray (inf where parallel: such
    a pair compares false); or (B, S, 4) and (B, S, K): every world's own segments (`layout_pool`). The same
    float ops as `cast_segments`; the range test is applied once, to the minimum, since the nearest hit is within
    range exactly when any is. One pointwise loop, no (B, K, S) tensor nor reduction.
    """
    best = None
    own = seg.dim() == 3
    for s in range(seg.shape[-2]):
        if own:  # (B, 1) each
            (ax, ay, ex, ey), inv = seg[:, s, :, None].unbind(1), inv_denom[:, s]
        else:
            ax, ay, ex, ey, inv = seg[s, 0], seg[s, 1], seg[s, 2], seg[s, 3], inv_denom[s]
        rx, ry = ax - ox, ay - oy  # (B, 1)
        t = (rx * ey - ry * ex) * inv
        along = (rx * uy - ry * ux) * inv  # where the hit lies along the segment, 0 to 1
        if strict:
            ok = (t > 0) & (along > 0) & (along < 1)
        else:
            ok = (t > 0) & (along >= 0) & (along <= 1)
        hit = torch.where(ok, t, INF)
        best = hit if best is None else torch.minimum(best, hit)
    if best is None:
        return ox.new_full((ox.shape[0], ux.shape[0]), INF)
    return torch.where(best < max_range if strict else best <= max_range, best, INF)


def _ray_circle(qx: Tensor, qy: Tensor, ux: Tensor, uy: Tensor, max_range: float, radius: float, waterworld: bool):
    """Ray-circle test for robot-relative centres (qx, qy) and ray directions (ux, uy), broadcast together.

    Returns (key, range): `key` orders hits (inf: no hit); `range` is what the sensor reports. Surface mode takes
    the half chord from the centre's distance to the ray's line (r^2 - perp^2), which keeps float32's precision
    on grazing rays (r^2 - |q|^2 + along^2 cancels two large terms).
    """
    if waterworld:  # the demo's line_point_intersect, quirk included (docs/world.md)
        perp = (ux * qy - uy * qx).abs()  # distance of the centre to the ray line
        up_x, up_y = qx + perp * uy, qy - perp * ux  # up = p0 + d * (D.y, -D.x) / |D|, robot-relative
        ua = torch.where(ux.abs() > uy.abs(), up_x / ux, up_y / uy)  # the demo's ua, times max_range
        key = torch.where((perp <= radius) & (ua > 0) & (ua < max_range), ua, INF)
        return key, torch.sqrt(up_x * up_x + up_y * up_y)
    along = qx * ux + qy * uy  # projection of the centre on the ray
    perp = qx * uy - qy * ux  # signed distance of the centre to the ray's line
    half = torch.sqrt(radius * radius - perp * perp)  # nan where the line misses: nan compares false
    near = along - half
    key = torch.where((along + half > 0) & (near <= max_range), near.clamp_min(0), INF)
    return key, key


def cast_circles(
    origin: Tensor,
    dirs: Tensor,
    max_range: float,
    centres: Tensor,
    radius: float,
    alive: Tensor,
    waterworld: bool,
    payload: Sequence[Tensor] = (),
    unroll: bool = False,
    slots: int | None = None,
) -> tuple[Tensor | None, ...]:
    """Nearest live circle along each ray: (key, range, then each of `payload` (B, N) at that circle), each
    (B, K), and `overflow`.

    origin (B, 2), dirs (K, 2), centres (B, N, 2), alive (B, N). Surface mode gives the true ray-circle
    distance, 0 when the ray starts inside a circle. Ties go to the lower index; a ray that hits nothing has key
    inf, its payload the first circle's (or 0 from the unrolled loop). `unroll` loops over the circles keeping a
    running minimum and the payload of its circle: many more ops in eager mode, but one fused, vectorised loop
    under `torch.compile`, without the gathers (indirect loads, which inductor's CPU code leaves scalar) that an
    index of the nearest circle would need.

    `slots` (unrolled surface mode only) makes the loop visit only the first `slots` circles, by index,
    within reach of the rays (centre within max_range + radius + 1; a farther circle cannot be hit), so the
    results are the same. `overflow` (B,) flags the worlds with more circles in reach, whose results are
    then incomplete: the caller recomputes those. It is None without `slots`.
    """
    ux, uy = dirs[:, 0], dirs[:, 1]  # (K,)
    qx = centres[..., 0] - origin[:, 0, None]  # (B, N) robot -> centre
    qy = centres[..., 1] - origin[:, 1, None]
    if not unroll:
        key, hit_range = _ray_circle(qx[..., None], qy[..., None], ux, uy, max_range, radius, waterworld)  # (B, N, K)
        key = torch.where(alive[..., None], key, INF)
        best, index = key.min(dim=1)
        carried = [torch.gather(values, 1, index) for values in payload]
        return best, torch.gather(hit_range, 1, index[:, None, :]).squeeze(1), *carried, None
    overflow = None
    if slots is not None and not waterworld:
        # the circles in reach, in index order, scattered into the slots (the rest into one spare column)
        reach = alive & (qx * qx + qy * qy <= (max_range + radius + 1) ** 2)
        B, n = reach.shape
        rank = torch.cumsum(reach.to(torch.int32), dim=1) - 1
        dest = torch.where(reach & (rank < slots), rank, slots).long()
        every = torch.arange(n, device=reach.device).expand(B, n)
        slot_index = torch.zeros(B, slots + 1, dtype=torch.long, device=reach.device).scatter(1, dest, every)
        slot_index = slot_index[:, :slots]
        count = rank[:, -1] + 1
        overflow = count > slots
        alive = torch.arange(slots, device=reach.device) < count[:, None]
        qx, qy = torch.gather(qx, 1, slot_index), torch.gather(qy, 1, slot_index)
        payload = [torch.gather(values, 1, slot_index) for values in payload]
    # Per circle, (B, 1) values hoisted out of the ray loop. A dead circle sits at x = inf, where every ray's
    # test is nan or inf and so misses (surface mode), or is masked (the demo's test).
    if not waterworld:
        qx = torch.where(alive, qx, INF)
    best = origin.new_full((origin.shape[0], dirs.shape[0]), INF)
    best_range, carried = best, [torch.zeros_like(best) for _ in payload]
    for n in range(qx.shape[1]):
        cx, cy = qx[:, n, None], qy[:, n, None]
        if waterworld:
            key, hit_range = _ray_circle(cx, cy, ux, uy, max_range, radius, waterworld)  # (B, K)
            key = torch.where(alive[:, n, None], key, INF)
        else:  # `_ray_circle`'s surface mode, its range test applied once to the minimum below
            along = cx * ux + cy * uy
            perp = cx * uy - cy * ux
            half = torch.sqrt(radius * radius - perp * perp)
            key = torch.where(along + half > 0, (along - half).clamp_min(0), INF)
        closer = key < best
        best = torch.where(closer, key, best)
        if waterworld:  # in surface mode the range is the key: `best` itself
            best_range = torch.where(closer, hit_range, best_range)
        carried = [torch.where(closer, values[:, n, None], kept) for values, kept in zip(payload, carried, strict=True)]
    if not waterworld:
        best = best_range = torch.where(best <= max_range, best, INF)
    return best, best_range, *carried, overflow


def segment_push(pos: Tensor, prev: Tensor, radius: float, seg_a: Tensor, seg_e: Tensor) -> Tensor:
    """Correction that moves circles at `pos` (..., 2) out of every segment they overlap.

    A circle whose centre crossed a segment's line since `prev` is pushed back to the side it came from,
    so fast movers cannot tunnel. Corrections of several segments are combined per axis (largest push each
    way), which is exact for the perpendicular walls of the layouts and never doubles a shared corner.
    Works on x and y apart (no trailing axis of 2) so the compiled loop vectorises.
    """
    ax, ay, ex, ey = seg_a[:, 0], seg_a[:, 1], seg_e[:, 0], seg_e[:, 1]
    seg_len = torch.sqrt(ex * ex + ey * ey)
    rx, ry = pos[..., 0, None] - ax, pos[..., 1, None] - ay  # (..., S)
    t = ((rx * ex + ry * ey) / (seg_len * seg_len)).clamp(0, 1)
    dx, dy = rx - t * ex, ry - t * ey
    dist = torch.sqrt(dx * dx + dy * dy)
    side_before = ex * (prev[..., 1, None] - ay) - ey * (prev[..., 0, None] - ax)
    crossed = ((ex * ry - ey * rx) * side_before < 0) & (t > 0) & (t < 1)
    sign = torch.sign(side_before)
    use_back = crossed | (dist < 1e-12)  # back: the unit normal towards the side it came from
    inv = 1.0 / dist.clamp_min(1e-12)
    depth = torch.where(crossed, radius + dist, radius - dist).clamp_min(0)
    push_x = torch.where(use_back, -ey / seg_len * sign, dx * inv) * depth
    push_y = torch.where(use_back, ex / seg_len * sign, dy * inv) * depth
    push_x = push_x.clamp_min(0).amax(dim=-1) + push_x.clamp_max(0).amin(dim=-1)
    push_y = push_y.clamp_min(0).amax(dim=-1) + push_y.clamp_max(0).amin(dim=-1)
    return torch.stack((push_x, push_y), dim=-1)


class Walls:
    """A fixed set of segments, with the per-segment constants of `segment_push_walls`.

    seg_a (S, 2) start points, seg_e (S, 2) = end - start. Each segment is classed `h` (horizontal, e_y == 0),
    `v` (vertical, e_x == 0) or `g` (general); the constants are the float32 values `segment_push` computes.
    """

    def __init__(self, seg_a: Tensor, seg_e: Tensor) -> None:
        self.seg_a, self.seg_e = seg_a, seg_e
        seg_len = torch.sqrt(seg_e[:, 0] * seg_e[:, 0] + seg_e[:, 1] * seg_e[:, 1])
        self.len2 = seg_len * seg_len  # (S,) a tensor: a division by a constant would compile to a reciprocal
        back_x, back_y = -seg_e[:, 1] / seg_len, seg_e[:, 0] / seg_len
        rows = torch.stack((seg_a[:, 0], seg_a[:, 1], seg_e[:, 0], seg_e[:, 1], back_x, back_y), -1)
        self.consts: Sequence[tuple[float, ...]] = [tuple(row) for row in rows.cpu().tolist()]
        # (S,) each: start x, y, end - start x, y, squared length, the unit normal back x, y (`_push_all`'s)
        columns = (seg_a[:, 0], seg_a[:, 1], seg_e[:, 0], seg_e[:, 1], self.len2, back_x, back_y)
        self.table = tuple(column.contiguous() for column in columns)
        self.kinds: Sequence[str] = ["h" if ey == 0 else "v" if ex == 0 else "g" for _, _, ex, ey, _, _ in self.consts]


def segments_near_boxes(segments: Tensor, x0: Tensor, y0: Tensor, x1: Tensor, y1: Tensor) -> Tensor:
    """Whether each segment (..., S, 4) meets each box [x0, x1] x [y0, y1] (C,): (..., C, S) bool, by separating
    axes (the two of the box, then the segment's normal)."""
    ax, ay, bx, by = (v[..., None, :] for v in segments.unbind(-1))  # (..., 1, S)
    x0, y0, x1, y1 = (v[:, None] for v in (x0, y0, x1, y1))  # (C, 1)
    overlap = (torch.minimum(ax, bx) <= x1) & (torch.maximum(ax, bx) >= x0)
    overlap &= (torch.minimum(ay, by) <= y1) & (torch.maximum(ay, by) >= y0)
    nx, ny = by - ay, ax - bx
    line = nx * ax + ny * ay
    corners = torch.stack((nx * x0 + ny * y0, nx * x1 + ny * y0, nx * x0 + ny * y1, nx * x1 + ny * y1))
    return overlap & (corners.amin(0) <= line) & (corners.amax(0) >= line)


class WorldWalls:
    """Every world's own segments (`layout_pool`): a pool of P layouts (P, S, 4), of which `assign` gives each
    world one (`plan` (B,), changed in place: the graphs read it as an input).

    A circle tests only the segments near it: per plan and cell of a grid of `CELL`-unit cells, `table` (7, P * C,
    M) holds the segment_push constants (start x, y, end - start x, y, squared length, the unit normal back x, y)
    of the at most M segments within `reach` of the cell (the rest padded with `padding`), where `reach` bounds how
    far a wall that pushes a circle after its move can be (`physics.wall_reach`): the others would push it by 0,
    so the pushes are those against all S."""

    CELL = 40.0

    def __init__(
        self, pool: Tensor, num_worlds: int, width: float, height: float, reach: float, padding: tuple[float, ...]
    ) -> None:
        P, S = pool.shape[:2]
        self.pool = pool  # (P, S, 4) the plans' segments
        self.cols, self.rows = math.ceil(width / self.CELL), math.ceil(height / self.CELL)
        cols = torch.arange(self.cols, device=pool.device).repeat(self.rows) * self.CELL
        rows = torch.arange(self.rows, device=pool.device).repeat_interleave(self.cols) * self.CELL
        if math.isinf(reach):
            near = torch.ones(P, self.rows * self.cols, S, dtype=torch.bool, device=pool.device)
        else:
            far = self.CELL + reach
            near = segments_near_boxes(pool, cols - reach, rows - reach, cols + far, rows + far)
        most = max(1, int(near.sum(-1).max()))
        first = torch.sort((~near).to(torch.uint8), dim=-1, stable=True).indices[..., :most]  # the near ones first
        index = torch.where(torch.arange(most, device=pool.device) < near.sum(-1, keepdim=True), first, S)
        padded = torch.cat((pool, pool.new_tensor(padding).expand(P, 1, 4)), 1)  # (P, S + 1, 4)
        seg = padded[torch.arange(P, device=pool.device)[:, None, None], index]  # (P, C, M, 4)
        ax, ay = seg[..., 0], seg[..., 1]
        ex, ey = seg[..., 2] - ax, seg[..., 3] - ay
        seg_len = torch.sqrt(ex * ex + ey * ey)
        consts = torch.stack((ax, ay, ex, ey, seg_len * seg_len, -ey / seg_len, ex / seg_len))  # (7, P, C, M)
        self.table = consts.reshape(7, P * self.rows * self.cols, most).contiguous()
        self.plan = torch.zeros(num_worlds, dtype=torch.long, device=pool.device)
        self.push = partial(segment_push_world_walls, walls=self)

    def compile_push(self, options: dict) -> None:
        """Make `push` a graph of its own, which the compiled tick calls (fused into the objects' graph, inductor
        computes the gathered pushes once per use: 4x the time)."""
        graph = torch.compile(self.push, dynamic=False, options=options)
        self.push = torch.compiler.disable(lambda px, py, qx, qy, radius: graph(px, py, qx, qy, radius))

    def assign(self, index: Tensor, layout: Tensor) -> None:
        """Worlds `index` (n,) take the pool's layouts `layout` (n,)."""
        self.plan.index_copy_(0, index, layout)

    def near(self, px: Tensor, py: Tensor) -> Tensor:
        """The constants (7, B, ..., M) of the segments near the circles at (px, py) (B, ...) of each world."""
        col = (px / self.CELL).long().clamp(0, self.cols - 1)
        row = (py / self.CELL).long().clamp(0, self.rows - 1)
        plan = self.plan.view(-1, *([1] * (px.dim() - 1)))
        return self.table[:, (plan * self.rows + row) * self.cols + col]


def segment_push_world_walls(
    px: Tensor, py: Tensor, qx: Tensor, qy: Tensor, radius: float, walls: WorldWalls
) -> tuple[Tensor, Tensor]:
    """`segment_push_walls` with every world's own segments: circles (B,) or (B, N) against the segments near
    them in their world's plan (`WorldWalls.near`) at once, as `segment_push` computes it."""
    return _push_all(px, py, qx, qy, radius, *walls.near(px, py).unbind(0))  # (B, ..., M) each


def _push_all(px, py, qx, qy, radius, ax, ay, ex, ey, len2, back_x, back_y) -> tuple[Tensor, Tensor]:
    """`segment_push`'s float ops for circles at (px, py) (...) that came from (qx, qy) against segments given by
    their constants (`Walls.table`'s rows), (S,) for all circles or (..., S) each circle's own."""
    rx, ry = px[..., None] - ax, py[..., None] - ay  # (..., S)
    t = ((rx * ex + ry * ey) / len2).clamp(0, 1)
    dx, dy = rx - t * ex, ry - t * ey
    dist = torch.sqrt(dx * dx + dy * dy)
    side_before = ex * (qy[..., None] - ay) - ey * (qx[..., None] - ax)
    crossed = ((ex * ry - ey * rx) * side_before < 0) & (t > 0) & (t < 1)
    sign = torch.sign(side_before)
    use_back = crossed | (dist < 1e-12)
    inv = 1.0 / dist.clamp_min(1e-12)
    depth = torch.where(crossed, radius + dist, radius - dist).clamp_min(0)
    push_x = torch.where(use_back, back_x * sign, dx * inv) * depth
    push_y = torch.where(use_back, back_y * sign, dy * inv) * depth
    push_x = push_x.clamp_min(0).amax(dim=-1) + push_x.clamp_max(0).amin(dim=-1)
    push_y = push_y.clamp_min(0).amax(dim=-1) + push_y.clamp_max(0).amin(dim=-1)
    return push_x, push_y


def segment_push_walls(
    px: Tensor, py: Tensor, qx: Tensor, qy: Tensor, radius: float, walls: Walls | WorldWalls
) -> tuple[Tensor, Tensor]:
    """`segment_push` against `walls` for circles at (px, py) that came from (qx, qy), as (push_x, push_y).

    One segment at a time with its constants inlined (no (..., S) tensors nor reductions: one pointwise loop
    under `torch.compile`), leaving out the terms that vanish on axis-aligned segments (their zero products),
    so the layouts' walls cost about half a general segment. Every nonzero term is the same float32
    operation as in `segment_push`, so the pushes are the same values. Every world's own walls (`WorldWalls`)
    go to `segment_push_world_walls`. Run eagerly (not traced by `torch.compile` or `torch.export`), it tests
    all the walls at once instead (`_push_all`: the same values), since there each op's call costs more than
    its loop: a few ops on (..., S) in place of some twenty per wall.
    """
    if isinstance(walls, WorldWalls):
        return walls.push(px, py, qx, qy, radius)
    if walls.kinds and not torch.compiler.is_compiling():
        return _push_all(px, py, qx, qy, radius, *walls.table)
    hi_x = lo_x = hi_y = lo_y = None
    for s, ((ax, ay, ex, ey, back_x, back_y), kind) in enumerate(zip(walls.consts, walls.kinds, strict=True)):
        len2 = walls.len2[s]
        rx, ry = px - ax, py - ay
        if kind == "h":
            t = (rx * ex / len2).clamp(0, 1)
            dx, dy = rx - t * ex, ry
            side_before, side_now = ex * (qy - ay), ex * ry
        elif kind == "v":
            t = (ry * ey / len2).clamp(0, 1)
            dx, dy = rx, ry - t * ey
            side_before, side_now = -(ey * (qx - ax)), -(ey * rx)
        else:
            t = ((rx * ex + ry * ey) / len2).clamp(0, 1)
            dx, dy = rx - t * ex, ry - t * ey
            side_before, side_now = ex * (qy - ay) - ey * (qx - ax), ex * ry - ey * rx
        dist = torch.sqrt(dx * dx + dy * dy)
        crossed = (side_now * side_before < 0) & (t > 0) & (t < 1)
        sign = torch.sign(side_before)
        use_back = crossed | (dist < 1e-12)
        inv = 1.0 / dist.clamp_min(1e-12)
        depth = torch.where(crossed, radius + dist, radius - dist).clamp_min(0)
        push_x = torch.where(use_back, 0.0 if kind == "h" else back_x * sign, dx * inv) * depth
        push_y = torch.where(use_back, 0.0 if kind == "v" else back_y * sign, dy * inv) * depth
        if hi_x is None:
            hi_x, lo_x, hi_y, lo_y = push_x.clamp_min(0), push_x.clamp_max(0), push_y.clamp_min(0), push_y.clamp_max(0)
        else:
            hi_x, lo_x = torch.maximum(hi_x, push_x), torch.minimum(lo_x, push_x)
            hi_y, lo_y = torch.maximum(hi_y, push_y), torch.minimum(lo_y, push_y)
    if hi_x is None:
        return torch.zeros_like(px), torch.zeros_like(py)
    return hi_x + lo_x, hi_y + lo_y


def segment_distance(points: Tensor, seg_a: Tensor, seg_e: Tensor) -> Tensor:
    """Smallest distance from points (..., 2) to any segment, (...)."""
    seg_len2 = (seg_e * seg_e).sum(-1)
    rel = points[..., None, :] - seg_a
    t = ((rel * seg_e).sum(-1) / seg_len2).clamp(0, 1)
    return torch.linalg.vector_norm(rel - t[..., None] * seg_e, dim=-1).amin(dim=-1)


def segment_distance_xy(px: Tensor, py: Tensor, seg_a: Tensor, seg_e: Tensor) -> Tensor:
    """`segment_distance` for points given as x and y (...), the same up to float rounding (a few ulp): it
    works on x and y apart and takes the square root of the smallest squared distance, about half the ops.
    Segments (S, 2), or (n, 1, S, 2) for points (n, M): each row's own."""
    ax, ay, ex, ey = seg_a[..., 0], seg_a[..., 1], seg_e[..., 0], seg_e[..., 1]
    rx, ry = px[..., None] - ax, py[..., None] - ay  # (..., S)
    t = ((rx * ex + ry * ey) / (ex * ex + ey * ey)).clamp(0, 1)
    dx, dy = rx - t * ex, ry - t * ey
    return (dx * dx + dy * dy).amin(dim=-1).sqrt()


def segments_cross(p: Tensor, q: Tensor, seg_a: Tensor, seg_b: Tensor) -> Tensor:
    """Whether each segment p-q (..., 2) properly crosses any segment seg_a-seg_b (S, 2): (...,) bool."""

    def side(o, u, v):  # sign of (u - o) x (v - o)
        return (u[..., 0] - o[..., 0]) * (v[..., 1] - o[..., 1]) - (u[..., 1] - o[..., 1]) * (v[..., 0] - o[..., 0])

    p, q = p[..., None, :], q[..., None, :]
    return ((side(seg_a, seg_b, p) * side(seg_a, seg_b, q) < 0) & (side(p, q, seg_a) * side(p, q, seg_b) < 0)).any(-1)

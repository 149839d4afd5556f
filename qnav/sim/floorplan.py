"""Floor plans generated from a seed: a corridor, rooms split off on either side of it, a doorway in every
dividing wall, and static furniture (docs/world.md, layout `procedural`).

The plan is a binary space partition. Each split wall gets one doorway, so the rooms form a tree of doorways and
every room is reachable; no later wall may end inside a doorway. Each room that borders the corridor also opens
onto it. Furniture stands at least `door_width` from every wall and from other furniture, so it never closes a
way. Pure Python on `random.Random(seed)`: the same seed and sizes give the same plan on any machine.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

Segment = tuple[float, float, float, float]
END_MARGIN = 10.0  # a doorway keeps this far from its wall's ends, and a wall ends this far from a doorway


@dataclass(frozen=True)
class Room:
    x0: float
    y0: float
    x1: float
    y1: float


@dataclass(frozen=True)
class Doorway:
    """An opening in a wall along `axis` ("x": a horizontal wall at y = `at`), spanning [lo, hi]."""

    axis: str
    at: float
    lo: float
    hi: float


def wall_with_doorways(axis: str, at: float, lo: float, hi: float, doorways: list[Doorway]) -> list[Segment]:
    """The wall from `lo` to `hi` along `axis` at `at`, less the doorways on it."""
    cuts = sorted((d.lo, d.hi) for d in doorways if d.axis == axis and d.at == at and d.lo < hi and d.hi > lo)
    pieces, start = [], lo
    for cut_lo, cut_hi in cuts:
        if cut_lo > start:
            pieces.append((start, cut_lo))
        start = max(start, cut_hi)
    if start < hi:
        pieces.append((start, hi))
    if axis == "x":
        return [(a, at, b, at) for a, b in pieces]
    return [(at, a, at, b) for a, b in pieces]


class _Planner:
    """One plan's state while it is drawn: the rooms, walls and doorways so far."""

    def __init__(self, rng: random.Random, room_min: float, door_width: float) -> None:
        self.rng, self.room_min, self.door_width = rng, room_min, door_width
        self.walls: list[tuple[str, float, float, float]] = []  # (axis, at, lo, hi) before doorways are cut
        self.doorways: list[Doorway] = []
        self.rooms: list[Room] = []

    def doorway(self, axis: str, at: float, lo: float, hi: float) -> None:
        start = self.rng.uniform(lo + END_MARGIN, hi - END_MARGIN - self.door_width)
        self.doorways.append(Doorway(axis, at, start, start + self.door_width))

    def split_at(self, lo: float, hi: float, axis: str, ends: tuple[float, float]) -> float | None:
        """A split position in [lo + room_min, hi - room_min] whose wall (perpendicular to `axis`) ends on no
        doorway of the walls at `ends`; None when 20 draws find none."""
        blocked = [(d.lo - END_MARGIN, d.hi + END_MARGIN) for d in self.doorways if d.axis == axis and d.at in ends]
        for _ in range(20):
            at = self.rng.uniform(lo + self.room_min, hi - self.room_min)
            if not any(a <= at <= b for a, b in blocked):
                return at
        return None

    def partition(self, room: Room) -> None:
        """Split `room` in two along its longer side, with a doorway between the halves, and recurse."""
        w, h = room.x1 - room.x0, room.y1 - room.y0
        longest = max(w, h)
        stop_early = longest < 3 * self.room_min and self.rng.random() < 0.3
        if longest < 2 * self.room_min or stop_early:
            self.rooms.append(room)
            return
        if w >= h:  # a vertical wall at x = at, from y0 to y1
            at = self.split_at(room.x0, room.x1, "x", (room.y0, room.y1))
            if at is None:
                self.rooms.append(room)
                return
            self.walls.append(("y", at, room.y0, room.y1))
            self.doorway("y", at, room.y0, room.y1)
            halves = Room(room.x0, room.y0, at, room.y1), Room(at, room.y0, room.x1, room.y1)
        else:  # a horizontal wall at y = at, from x0 to x1
            at = self.split_at(room.y0, room.y1, "y", (room.x0, room.x1))
            if at is None:
                self.rooms.append(room)
                return
            self.walls.append(("x", at, room.x0, room.x1))
            self.doorway("x", at, room.x0, room.x1)
            halves = Room(room.x0, room.y0, room.x1, at), Room(room.x0, at, room.x1, room.y1)
        for half in halves:
            self.partition(half)

    def furniture(self, count: int, size: float) -> list[Segment]:
        """Up to `count` closed boxes of side in [size / 2, size], each `door_width` clear of every wall and box."""
        boxes: list[Room] = []
        gap = self.door_width
        weights = [(r.x1 - r.x0) * (r.y1 - r.y0) for r in self.rooms]
        for _ in range(count):
            for _ in range(30):
                room = self.rng.choices(self.rooms, weights)[0]
                side = self.rng.uniform(size / 2, size)
                x_lo, x_hi = room.x0 + gap, room.x1 - gap - side
                y_lo, y_hi = room.y0 + gap, room.y1 - gap - side
                if x_lo > x_hi or y_lo > y_hi:
                    continue
                x, y = self.rng.uniform(x_lo, x_hi), self.rng.uniform(y_lo, y_hi)
                new = Room(x, y, x + side, y + side)
                apart = all(
                    new.x0 >= b.x1 + gap or b.x0 >= new.x1 + gap or new.y0 >= b.y1 + gap or b.y0 >= new.y1 + gap
                    for b in boxes
                )
                if apart:
                    boxes.append(new)
                    break
        return [seg for b in boxes for seg in box_sides(b.x0, b.y0, b.x1, b.y1)]


def box_sides(x0: float, y0: float, x1: float, y1: float) -> list[Segment]:
    """A closed rectangle as four segments: top, right, bottom, left."""
    return [(x0, y0, x1, y0), (x1, y0, x1, y1), (x1, y1, x0, y1), (x0, y1, x0, y0)]


def generate(
    width: float,
    height: float,
    seed: int,
    room_min: float,
    corridor_width: float,
    door_width: float,
    clutter: int,
    clutter_size: float,
) -> list[Segment]:
    """The inner walls (no border box) of the plan that `seed` draws in a `width` x `height` world.

    The corridor runs along the longer side, when that leaves at least one `room_min` on each side of it; the
    plan is drawn with x as the longer side and transposed when the world is taller than wide."""
    rng = random.Random(seed)
    tall = height > width
    long, short = (height, width) if tall else (width, height)
    plan = _Planner(rng, room_min, door_width)
    if corridor_width > 0 and short >= 2 * room_min + corridor_width:
        top = rng.uniform(room_min, short - room_min - corridor_width)
        bottom = top + corridor_width
        plan.partition(Room(0.0, 0.0, long, top))
        plan.partition(Room(0.0, bottom, long, short))
        for room in plan.rooms:  # every room along the corridor opens onto it
            side = top if room.y1 == top else bottom if room.y0 == bottom else None
            if side is not None:
                plan.doorway("x", side, room.x0, room.x1)
        plan.walls += [("x", top, 0.0, long), ("x", bottom, 0.0, long)]
    else:
        plan.partition(Room(0.0, 0.0, long, short))
    segments = [seg for wall in plan.walls for seg in wall_with_doorways(*wall, plan.doorways)]
    segments += plan.furniture(clutter, clutter_size)
    if tall:
        segments = [(y1, x1, y2, x2) for x1, y1, x2, y2 in segments]
    return [tuple(round(v, 3) for v in seg) for seg in segments]

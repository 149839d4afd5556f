"""Wall layouts as segments [x1, y1, x2, y2] in world units, and how many objects their free space holds."""

from __future__ import annotations

import math
from enum import StrEnum
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # for annotations only: the config imports this module
    from qnav.sim.config import ScenarioConfig


class Layout(StrEnum):
    open = "open"
    office = "office"
    custom = "custom"


def box(x: float, y: float, w: float, h: float, open_left: bool = False) -> list[list[float]]:
    """A rectangle as top, right, bottom, left segments (the demo's util_add_box order)."""
    sides = [[x, y, x + w, y], [x + w, y, x + w, y + h], [x + w, y + h, x, y + h], [x, y + h, x, y]]
    return sides[:3] if open_left else sides


def wall_segments(config: ScenarioConfig) -> list[list[float]]:
    """All segments of the scenario's layout, the border box first."""
    border = box(0.0, 0.0, config.width, config.height)
    if config.layout is Layout.open:
        return border
    if config.layout is Layout.office:
        return border + box(100, 100, 200, 300, open_left=True) + box(400, 100, 200, 300, open_left=True)
    return border + [list(map(float, seg)) for seg in config.walls]


def wall_length(config: ScenarioConfig) -> float:
    return sum(math.hypot(x2 - x1, y2 - y1) for x1, y1, x2, y2 in wall_segments(config))


def object_capacity(config: ScenarioConfig) -> int:
    """Most objects the free space holds: their footprints may cover at most half of it."""
    reach = config.object_radius + config.spawn_margin
    free_area = config.width * config.height - wall_length(config) * 2 * reach
    footprint = math.pi * reach**2
    return max(0, int(0.5 * free_area / footprint))

"""Top-down RGB pictures of one world: walls, red obstacles, blue targets, the robot, its rays up to what each one
senses, the path it took (and in the goal task the goal and the guide's waypoint)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from qnav.sim import World

BACKGROUND, WALL, RAY, PATH = (255, 255, 255), (40, 40, 40), (190, 190, 190), (150, 215, 160)
TARGET, OBSTACLE, ROBOT = (40, 90, 230), (220, 40, 40), (30, 160, 60)
GOAL, WAYPOINT = (250, 170, 0), (120, 200, 250)
SENSED = (WALL, TARGET, OBSTACLE)  # a ray's end point, coloured by what it hit (its smallest range slot)


def _disc(image: np.ndarray, x: float, y: float, radius: float, colour: tuple[int, int, int]) -> None:
    h, w = image.shape[:2]
    x0, x1 = max(int(x - radius), 0), min(int(x + radius) + 2, w)
    y0, y1 = max(int(y - radius), 0), min(int(y + radius) + 2, h)
    if x0 >= x1 or y0 >= y1:
        return
    yy, xx = np.mgrid[y0:y1, x0:x1]
    inside = (xx + 0.5 - x) ** 2 + (yy + 0.5 - y) ** 2 <= radius**2
    image[y0:y1, x0:x1][inside] = colour


def _line(image: np.ndarray, x1: float, y1: float, x2: float, y2: float, colour, width: int = 1) -> None:
    h, w = image.shape[:2]
    n = int(max(abs(x2 - x1), abs(y2 - y1))) + 1
    xs = np.linspace(x1, x2, n)
    ys = np.linspace(y1, y2, n)
    for dx in range(-(width // 2), width - width // 2):
        for dy in range(-(width // 2), width - width // 2):
            cx = np.clip((xs + dx).astype(int), 0, w - 1)
            cy = np.clip((ys + dy).astype(int), 0, h - 1)
            image[cy, cx] = colour


def _polyline(image: np.ndarray, points: np.ndarray, colour, width: int = 1) -> None:
    """The line through `points` (M, 2), each piece sampled at least once per pixel, in one go."""
    h, w = image.shape[:2]
    steps = int(np.abs(np.diff(points, axis=0)).max()) + 2
    t = np.linspace(0.0, 1.0, steps)[None, :, None]
    samples = (points[:-1, None] + t * (points[1:] - points[:-1])[:, None]).reshape(-1, 2)
    for dx in range(-(width // 2), width - width // 2):
        for dy in range(-(width // 2), width - width // 2):
            image[
                np.clip((samples[:, 1] + dy).astype(int), 0, h - 1), np.clip((samples[:, 0] + dx).astype(int), 0, w - 1)
            ] = colour


def ray_hits(world: World, index: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Where each ray of world `index` ends (K, 2), read from its observation, and what it senses there (K,):
    0 a wall, 1 a target, 2 an obstacle, -1 nothing within range."""
    c = world.config
    obs = world.obs[index].detach().cpu().numpy()
    slots = obs[: 5 * c.sensor.n_rays].reshape(-1, 5)[:, :3]
    ranges = slots.min(axis=1)
    sensed = np.where(ranges < 1.0, slots.argmin(axis=1), -1)
    robot = world.robot_pos[index].detach().cpu().numpy()
    ends = robot + world.ray_dirs.cpu().numpy() * (ranges * c.sensor.max_range)[:, None]
    return ends, sensed


def render_world(
    world: World, index: int = 0, rays: bool = True, path: Sequence[Sequence[float]] | None = None
) -> np.ndarray:
    """An (H, W, 3) uint8 picture of world `index`, one pixel per world unit; `path` is the robot's positions so
    far, drawn as a line."""
    c = world.config
    image = np.empty((int(c.height) + 1, int(c.width) + 1, 3), dtype=np.uint8)
    image[:] = BACKGROUND
    robot = world.robot_pos[index].detach().cpu().numpy()
    if path is not None and len(path) > 1:
        _polyline(image, np.asarray(path, dtype=np.float64), PATH, width=2)
    hits = ray_hits(world, index) if rays else None
    if hits is not None:
        for x, y in hits[0]:
            _line(image, robot[0], robot[1], x, y, RAY)
    seg_a, seg_e = world.walls_of(index)  # in a layout pool, each world has its own
    for (ax, ay), (ex, ey) in zip(seg_a.cpu().numpy(), seg_e.cpu().numpy(), strict=True):
        _line(image, ax, ay, ax + ex, ay + ey, WALL, width=3)
    pos = world.obj_pos[index].cpu().numpy()
    target = world.obj_target[index].cpu().numpy()
    alive = world.obj_alive[index].cpu().numpy()
    for (x, y), is_target, live in zip(pos, target, alive, strict=True):
        if live:
            _disc(image, x, y, c.object_radius, TARGET if is_target else OBSTACLE)
    if hits is not None:  # drawn over the objects: the points the laser reads
        for (x, y), what in zip(*hits, strict=True):
            if what >= 0:
                _disc(image, x, y, 2.5, tuple(v // 2 for v in SENSED[what]))
    if world.goal_task:  # the goal (amber) and, when a guide moves it, the waypoint shown as the target
        goal, beacon = world.goal[index].cpu().numpy(), world.beacon[index].cpu().numpy()
        if world.guide is not None and not np.allclose(goal, beacon):
            _disc(image, beacon[0], beacon[1], 4, WAYPOINT)
        _disc(image, goal[0], goal[1], c.goal_tolerance, GOAL)
    _disc(image, robot[0], robot[1], c.robot_radius, ROBOT)
    return image

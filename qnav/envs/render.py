"""Top-down RGB pictures of one world: walls, red obstacles, blue targets, the robot and its rays (and in the goal
task the goal and the guide's waypoint)."""

from __future__ import annotations

import numpy as np

from qnav.sim import World

BACKGROUND, WALL, RAY = (255, 255, 255), (40, 40, 40), (190, 190, 190)
TARGET, OBSTACLE, ROBOT = (40, 90, 230), (220, 40, 40), (30, 160, 60)
GOAL, WAYPOINT = (250, 170, 0), (120, 200, 250)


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


def render_world(world: World, index: int = 0, rays: bool = True) -> np.ndarray:
    """An (H, W, 3) uint8 picture of world `index`, one pixel per world unit."""
    c = world.config
    image = np.empty((int(c.height) + 1, int(c.width) + 1, 3), dtype=np.uint8)
    image[:] = BACKGROUND
    robot = world.robot_pos[index].detach().cpu().numpy()
    if rays:
        obs = world.obs[index].detach().cpu().numpy()
        ranges = obs[: 5 * c.sensor.n_rays].reshape(-1, 5)[:, :3].min(axis=1) * c.sensor.max_range
        for (ux, uy), r in zip(world.ray_dirs.cpu().numpy(), ranges, strict=True):
            _line(image, robot[0], robot[1], robot[0] + ux * r, robot[1] + uy * r, RAY)
    for (ax, ay), (ex, ey) in zip(world.seg_a.cpu().numpy(), world.seg_e.cpu().numpy(), strict=True):
        _line(image, ax, ay, ax + ex, ay + ey, WALL, width=3)
    pos = world.obj_pos[index].cpu().numpy()
    target = world.obj_target[index].cpu().numpy()
    alive = world.obj_alive[index].cpu().numpy()
    for (x, y), is_target, live in zip(pos, target, alive, strict=True):
        if live:
            _disc(image, x, y, c.object_radius, TARGET if is_target else OBSTACLE)
    if world.goal_task:  # the goal (amber) and, when a guide moves it, the waypoint shown as the target
        goal, beacon = world.goal[index].cpu().numpy(), world.beacon[index].cpu().numpy()
        if world.guide is not None and not np.allclose(goal, beacon):
            _disc(image, beacon[0], beacon[1], 4, WAYPOINT)
        _disc(image, goal[0], goal[1], c.goal_tolerance, GOAL)
    _disc(image, robot[0], robot[1], c.robot_radius, ROBOT)
    return image

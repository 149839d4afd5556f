"""Typed scenario settings for the simulator: every number of docs/world.md is a field here.

The dataclasses are plain Python (no Hydra import) so `qnav.sim` stays usable alone; `qnav.cli` registers
them in Hydra's ConfigStore, where the `str` enums make a typo in an override fail with the list of choices.
Validation runs in `__post_init__` and names the offending field.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field, fields, is_dataclass, replace
from enum import StrEnum
from typing import Any

from qnav.sim import maps
from qnav.sim.errors import ConfigError
from qnav.sim.layouts import (
    GRID_LAYOUTS,
    Layout,
    grid_of,
    measured_free_area,
    object_capacity,
    office_free_area,
)


class Boundary(StrEnum):
    """How the robot and objects are kept inside the world."""

    walls = "walls"  # circles collide with wall segments (robot pushed out, objects reflect)
    clamp = "clamp"  # the WaterWorld demo: centres clamped to [1, W-1] x [1, H-1], no radius


class WallContact(StrEnum):
    stop = "stop"  # velocity zeroed on contact, as the original demo does at the border
    slide = "slide"  # tangential part of the velocity kept


class ObstacleContact(StrEnum):
    respawn = "respawn"  # obstacle removed (and respawned per `respawn`), episode goes on
    terminate = "terminate"  # terminal transition: the paper's "collision sample"


class Task(StrEnum):
    chase = "chase"  # the paper's: catch targets, avoid obstacles (continuing or episodic)
    goal = "goal"  # reach a goal position (across the office) among obstacles; the episode ends there


class Respawn(StrEnum):
    immediate = "immediate"  # a new object of the same type at a random free position at once
    waterworld = "waterworld"  # the demo's trickle refill and ageing


class CircleRange(StrEnum):
    surface = "surface"  # true ray-circle intersection distance
    waterworld = "waterworld"  # the demo's item test, quirk included (docs/world.md)


class RayDirection(StrEnum):
    cos_sin = "cos_sin"  # ray k points along (cos a_k, sin a_k)
    sin_cos = "sin_cos"  # the demo's eyes: (sin a_k, cos a_k)


GOAL_INPUTS = ("beacon_cos", "beacon_sin", "beacon_distance")  # `sensor.goal_inputs`: after the laser's values


class ObstacleMotion(StrEnum):
    """How the moving obstacles move (targets always move straight)."""

    straight = "straight"  # the paper's: a constant velocity, reflected by walls
    social_force = "social_force"  # as people walk: steered off each other, the walls and the robot (`social_force`)


class ObjectCounts(StrEnum):
    """What the object counts mean in a layout other than the presets' office."""

    fixed = "fixed"  # the counts as given, in any layout
    free_area = "free_area"  # the counts are the 700 x 500 office's; they scale with this layout's free area


def _check(condition: bool, name: str, message: str) -> None:
    if not condition:
        raise ConfigError(f"{name}: {message}")


@dataclass
class SensorConfig:
    """The 360-degree laser: `n_rays` rays, 5 values each, then the robot's own vx, vy (and any `extras`)."""

    n_rays: int = 30
    fov: float = 360.0  # degrees covered by the rays
    angle_step: float | None = None  # radians between rays; None = fov / n_rays (12 deg for 30 rays)
    direction: RayDirection = RayDirection.cos_sin
    max_range: float = 120.0
    circle_range: CircleRange = CircleRange.surface
    normalize_velocity: bool = True  # sensed object velocity / object_speed, own velocity / terminal speed
    goal_inputs: bool = False  # goal task: append GOAL_INPUTS, the bearing and distance of the goal (or waypoint)
    goal_range: float = 860.0  # the goal inputs' distance is divided by it and capped at 1: one length in every
    # world, so a brain trained in the office (whose diagonal is about 860) reads a larger map's goal alike
    # a robot's laser (off by default; drawn from the world's generator): see `qnav.sim.sensing.perceive`
    range_noise: float = 0.0  # std of Gaussian noise on each ray's range, world units (one draw per ray and reading)
    drop_prob: float = 0.0  # probability that a ray returns nothing (reads as max range, no velocity)

    def __post_init__(self) -> None:
        _check(self.n_rays > 0, "sensor.n_rays", f"must be > 0, got {self.n_rays}")
        _check(self.range_noise >= 0, "sensor.range_noise", f"must be >= 0 (a std), got {self.range_noise}")
        _check(0 <= self.drop_prob <= 1, "sensor.drop_prob", f"must be in [0, 1], got {self.drop_prob}")
        _check(0 < self.fov <= 360, "sensor.fov", f"must be in (0, 360], got {self.fov}")
        _check(self.max_range > 0, "sensor.max_range", f"must be > 0, got {self.max_range}")
        _check(self.goal_range > 0, "sensor.goal_range", f"must be > 0, got {self.goal_range}")
        if self.angle_step is not None:
            _check(self.angle_step > 0, "sensor.angle_step", f"must be > 0, got {self.angle_step}")

    @property
    def extras(self) -> tuple[str, ...]:
        """The inputs after the laser's 5 * n_rays + 2 values (docs/world.md): none unless `goal_inputs`."""
        return GOAL_INPUTS if self.goal_inputs else ()

    @property
    def obs_dim(self) -> int:
        return self.n_rays * 5 + 2 + len(self.extras)

    def ray_angles(self) -> list[float]:
        step = self.angle_step if self.angle_step is not None else math.radians(self.fov) / self.n_rays
        return [k * step for k in range(self.n_rays)]


@dataclass
class RewardConfig:
    """Reward terms of docs/world.md; the paper's +1 / -1, a safety penalty and optional shaping."""

    target: float = 1.0
    obstacle: float = -1.0
    safety_penalty: float = 0.0  # k in -k * (1 - c / d_safe) when the clearance c < d_safe
    safety_step: float = 0.0  # a flat -k0 per step with c < d_safe (what safety_rate counts), beside the above
    wall: float = 0.0  # per step in wall contact
    step: float = 0.0  # per step
    idle: float = 0.0  # per step ending with the robot slower than idle_speed (stuck at a wall, or hovering)
    idle_speed: float = 2.0  # world units per tick (a tenth of the default terminal speed, 19)
    goal: float = 1.0  # task goal: on reaching the goal
    progress: float = 0.0  # task goal: per unit of distance gained toward the shown target (goal or waypoint)

    def __post_init__(self) -> None:
        _check(self.safety_penalty >= 0, "reward.safety_penalty", f"must be >= 0, got {self.safety_penalty}")
        _check(self.safety_step >= 0, "reward.safety_step", f"must be >= 0, got {self.safety_step}")
        _check(self.idle_speed >= 0, "reward.idle_speed", f"must be >= 0, got {self.idle_speed}")


@dataclass
class FloorPlanConfig:
    """The generator of the `procedural` layout (qnav.sim.floorplan); `layout_seed` picks the plan."""

    room_min: float = 120.0  # no room side is shorter (a room is split while it is twice as long)
    corridor_width: float = 80.0  # the corridor along the longer side; 0: rooms only
    door_width: float = 50.0  # every doorway
    clutter: int = 6  # pieces of furniture (closed square boxes), each door_width clear of walls and each other
    clutter_size: float = 30.0  # a piece's side, drawn in [clutter_size / 2, clutter_size]

    def __post_init__(self) -> None:
        _check(self.door_width > 0, "floorplan.door_width", f"must be > 0, got {self.door_width}")
        _check(
            self.room_min >= self.door_width + 20,
            "floorplan.room_min",
            f"must be at least door_width + 20 (a doorway and its jambs), got {self.room_min}",
        )
        _check(self.corridor_width >= 0, "floorplan.corridor_width", f"must be >= 0, got {self.corridor_width}")
        _check(self.clutter >= 0, "floorplan.clutter", f"must be >= 0, got {self.clutter}")
        _check(self.clutter_size > 0, "floorplan.clutter_size", f"must be > 0, got {self.clutter_size}")


@dataclass
class SocialForceConfig:
    """Obstacles that walk like people (`obstacle_motion: social_force`), after Helbing and Molnar's social force
    model (1995): each obstacle relaxes toward its preferred velocity, `object_speed` along its heading, and is
    pushed away from every other object, from the walls and from the robot by forces that fall off exponentially
    with the gap between their surfaces, weaker from behind. A push turns its heading, so a crowd wanders rather
    than crossing on rails. Units: world units and ticks; each force is a velocity change per tick."""

    relax: float = 10.0  # ticks in which an obstacle regains its preferred velocity (the model's tau)
    strength: float = 1.0  # the push of another object (or the robot) at touching distance
    range: float = 10.0  # the gap over which a push falls by a factor e
    wall_strength: float = 0.5  # the push of a wall at touching distance
    wall_range: float = 30.0  # walls farther from an obstacle's surface do not push it
    anisotropy: float = 0.5  # the weight of what is behind against what is ahead (1: all around alike)
    avoid_robot: bool = True  # False: the robot is invisible to the crowd (CrowdNav's test of a robot that must yield)

    def __post_init__(self) -> None:
        for name in ("relax", "range", "wall_range"):
            _check(getattr(self, name) > 0, f"social_force.{name}", f"must be > 0, got {getattr(self, name)}")
        for name in ("strength", "wall_strength"):
            _check(getattr(self, name) >= 0, f"social_force.{name}", f"must be >= 0, got {getattr(self, name)}")
        _check(0 <= self.anisotropy <= 1, "social_force.anisotropy", f"must be in [0, 1], got {self.anisotropy}")


def _coordinates(name: str, value: Any) -> list[float]:
    """`value` as a list of floats (ints accepted), or a ConfigError naming `name`."""
    numbers = isinstance(value, list | tuple) and all(
        isinstance(v, int | float) and not isinstance(v, bool) for v in value
    )
    _check(numbers, name, f"must be a list of numbers, got {value!r}")
    return [float(v) for v in value]


@dataclass
class ScenarioConfig:
    """A world of docs/world.md. Defaults are the `dynamic` preset's but for its safety penalty (0 here)."""

    name: str = "custom"
    width: float = 700.0
    height: float = 500.0
    layout: Layout = Layout.office  # open, office, custom, corridor, open_plan, warehouse, procedural, map
    # list[Any], not list[list[float]]: OmegaConf refuses ints in a list of lists of floats; checked below
    walls: list[Any] = field(default_factory=list)  # custom layout: [x1, y1, x2, y2] per segment
    layout_seed: int = 0  # procedural layout: the plan's seed
    layout_pool: int = 0  # procedural layout: N > 0, each world draws a plan of seeds layout_seed + 0..N-1 per episode
    floorplan: FloorPlanConfig = field(default_factory=FloorPlanConfig)  # procedural layout: the generator
    map: str | None = None  # map layout: a ROS map's YAML, a segment file (.json/.yaml) or a shipped map's name
    map_scale: float = 40.0  # map layout: world units per map metre (a robot of radius 10 is 0.25 m)
    map_tolerance: float = 1.0  # map layout: walls stay this many cells from the cells' edges at most; 0: exact
    object_counts: ObjectCounts = ObjectCounts.fixed  # free_area: the counts scale with the layout's free area
    boundary: Boundary = Boundary.walls
    # objects
    n_targets: int | None = 25
    n_obstacles: int | None = 25
    n_objects: int | None = None  # with target_fraction, instead of n_targets / n_obstacles
    target_fraction: float = 0.5
    random_types: bool = False  # each spawn draws its type (target with prob. target_fraction)
    object_radius: float = 10.0
    object_speed: float = 2.5  # max per-axis speed; 0 = stationary
    object_collisions: bool = False
    obstacle_motion: ObstacleMotion = ObstacleMotion.straight  # social_force: obstacles that walk like people
    social_force: SocialForceConfig = field(default_factory=SocialForceConfig)  # obstacle_motion: social_force
    spawn_margin: float = 10.0  # free space keeps this much clearance from walls and the robot
    # robot
    robot_radius: float = 10.0
    accel: float = 1.0
    damping: float = 0.95
    wall_contact: WallContact = WallContact.stop
    action_latency: int = 0  # ticks: the action applied is the one chosen this many ticks earlier (none at first)
    robot_start: list[float] | None = None  # fixed [x, y]; None = random free position each episode
    # events and episodes
    obstacle_contact: ObstacleContact = ObstacleContact.terminate
    respawn: Respawn = Respawn.immediate
    max_steps: int | None = 1000  # None = continuing task
    safety_distance: float = 15.0
    # the goal task (task: goal): start and goal at random free positions, the goal out of the start's sight
    task: Task = Task.chase
    goal_tolerance: float = 10.0  # reached when the robot's centre is this close to the goal
    goal_min_distance: float = 250.0  # straight-line distance from the start at least
    goal_behind_wall: bool = True  # when the layout has inner walls, a wall blocks the start's line to the goal
    goal_visible: bool = True  # the goal (or the planner's waypoint) shows on the laser as a target
    # WaterWorld rules (respawn: waterworld)
    refill_every: int = 10
    refill_prob: float = 0.25
    max_age: int = 5000
    age_check_every: int = 100
    age_removal_prob: float = 0.1
    random_initial_age: bool = False  # desynchronise worlds' ageing waves (docs/metrics.md): ages in [0, max_age)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)

    def __post_init__(self) -> None:
        self.layout, self.boundary = Layout(self.layout), Boundary(self.boundary)
        self.wall_contact, self.obstacle_contact = (
            WallContact(self.wall_contact),
            ObstacleContact(self.obstacle_contact),
        )
        self.respawn = Respawn(self.respawn)
        self.task = Task(self.task)
        self.object_counts = ObjectCounts(self.object_counts)
        self.obstacle_motion = ObstacleMotion(self.obstacle_motion)
        if isinstance(self.social_force, dict):
            self.social_force = SocialForceConfig(**self.social_force)
        if isinstance(self.floorplan, dict):
            self.floorplan = FloorPlanConfig(**self.floorplan)
        if isinstance(self.sensor, dict):
            self.sensor = SensorConfig(**self.sensor)
        if isinstance(self.reward, dict):
            self.reward = RewardConfig(**self.reward)
        self.sensor.direction = RayDirection(self.sensor.direction)
        self.sensor.circle_range = CircleRange(self.sensor.circle_range)
        self.walls = [_coordinates(f"walls[{i}]", seg) for i, seg in enumerate(self.walls)]
        if self.robot_start is not None:
            self.robot_start = _coordinates("robot_start", self.robot_start)
        _check(self.map_scale > 0, "map_scale", f"must be > 0, got {self.map_scale}")
        _check(0 <= self.map_tolerance <= 2, "map_tolerance", f"must be in [0, 2] cells, got {self.map_tolerance}")
        _check(
            self.map is None or self.layout is Layout.map,
            "map",
            f"is read only by layout map (scenario.layout=map); the layout is {self.layout}",
        )
        if self.layout is Layout.map:  # the map sets the world's size
            _check(self.map is not None, "map", "the map layout needs a map file: scenario.map=<file.yaml or .json>")
            loaded = maps.load(self.map, self.map_scale, self.map_tolerance)
            self.width, self.height = loaded.width, loaded.height
        for name in ("width", "height", "object_radius", "robot_radius", "accel"):
            _check(getattr(self, name) > 0, name, f"must be > 0, got {getattr(self, name)}")
        for name in ("object_speed", "spawn_margin", "safety_distance"):
            _check(getattr(self, name) >= 0, name, f"must be >= 0, got {getattr(self, name)}")
        _check(self.action_latency >= 0, "action_latency", f"must be >= 0 ticks, got {self.action_latency}")
        _check(0 <= self.damping < 1, "damping", f"must be in [0, 1), got {self.damping}")
        _check(0 <= self.target_fraction <= 1, "target_fraction", f"must be in [0, 1], got {self.target_fraction}")
        if self.n_objects is not None:
            _check(self.n_objects >= 0, "n_objects", f"must be >= 0, got {self.n_objects}")
        else:
            for name in ("n_targets", "n_obstacles"):
                value = getattr(self, name)
                _check(value is not None, name, "must be set when n_objects is null")
                _check(value >= 0, name, f"must be >= 0, got {value}")
        _check(self.max_steps is None or self.max_steps > 0, "max_steps", f"must be > 0 or null, got {self.max_steps}")
        for name in ("refill_every", "age_check_every", "max_age"):
            _check(getattr(self, name) > 0, name, f"must be > 0, got {getattr(self, name)}")
        for name in ("refill_prob", "age_removal_prob"):
            _check(0 <= getattr(self, name) <= 1, name, f"must be in [0, 1], got {getattr(self, name)}")
        if self.task is Task.goal:
            _check(self.goal_tolerance > 0, "goal_tolerance", f"must be > 0, got {self.goal_tolerance}")
            _check(self.goal_min_distance >= 0, "goal_min_distance", f"must be >= 0, got {self.goal_min_distance}")
            _check(self.max_steps is not None, "max_steps", "the goal task needs episodes (a timeout), not null")
            _check(self.boundary is Boundary.walls, "boundary", "the goal task needs boundary: walls")
            _check(
                self.goal_min_distance < 0.8 * self.diagonal,
                "goal_min_distance",
                f"{self.goal_min_distance} leaves no room in a {self.width} x {self.height} world",
            )
        _check(
            self.task is Task.goal or not self.sensor.goal_inputs,
            "sensor.goal_inputs",
            "needs task: goal (the inputs point at the goal or the planner's waypoint)",
        )
        if self.robot_start is not None:
            _check(len(self.robot_start) == 2, "robot_start", f"must be [x, y], got {self.robot_start}")
            x, y = self.robot_start
            _check(
                0 <= x <= self.width and 0 <= y <= self.height,
                "robot_start",
                f"{self.robot_start} is outside the world",
            )
        if self.layout is Layout.custom:
            _check(len(self.walls) > 0, "walls", "the custom layout needs at least one segment")
        for i, seg in enumerate(self.walls):
            _check(len(seg) == 4, f"walls[{i}]", f"must be [x1, y1, x2, y2], got {seg}")
            x1, y1, x2, y2 = seg
            _check((x1, y1) != (x2, y2), f"walls[{i}]", f"has zero length: {seg}")
            inside = all(0 <= x <= self.width for x in (x1, x2)) and all(0 <= y <= self.height for y in (y1, y2))
            _check(inside, f"walls[{i}]", f"{seg} lies outside the {self.width} x {self.height} world")
        _check(self.layout_pool >= 0, "layout_pool", f"must be >= 0, got {self.layout_pool}")
        if self.layout_pool:
            _check(
                self.layout is Layout.procedural,
                "layout_pool",
                f"draws procedural plans (scenario.layout=procedural); the layout is {self.layout}",
            )
            _check(self.task is Task.chase, "layout_pool", "the goal task plans on one layout: it needs task: chase")
        if self.layout is Layout.office:
            _check(self.width >= 600 and self.height >= 400, "layout", "office needs a world of at least 600 x 400")
        least = {Layout.corridor: (200, 300), Layout.warehouse: (210, 300)}.get(self.layout)
        if self.layout is Layout.procedural:
            least = (self.floorplan.room_min, self.floorplan.room_min)
            _check(
                self.floorplan.door_width >= 2 * self.robot_radius + 10,
                "floorplan.door_width",
                f"must be at least the robot's diameter + 10, got {self.floorplan.door_width}",
            )
        if least is not None:
            _check(
                self.width >= least[0] and self.height >= least[1],
                "layout",
                f"{self.layout} needs a world of at least {least[0]:g} x {least[1]:g}",
            )
        if self.layout in GRID_LAYOUTS:
            where = f"map: {self.map}" if self.layout is Layout.map else f"layout: {self.layout}"
            _check(bool((~grid_of(self).blocked).any()), where, "leaves no free space that the robot fits in")
        if self.boundary is Boundary.clamp:
            _check(self.layout is Layout.open, "boundary", "clamp (the WaterWorld rule) needs layout open")
        if self.obstacle_motion is ObstacleMotion.social_force:
            _check(self.object_speed > 0, "obstacle_motion", "social_force needs moving objects (object_speed > 0)")
        capacity = object_capacity(self)
        _check(
            self.total_objects <= capacity,
            "n_objects" if self.n_objects is not None else "n_targets + n_obstacles",
            f"{self.total_objects} objects do not fit the free space (at most {capacity} for these sizes)",
        )

    @property
    def count_scale(self) -> float:
        """What the object counts are multiplied by: the layout's free area over the office's (`object_counts`)."""
        if self.object_counts is ObjectCounts.fixed:
            return 1.0
        return measured_free_area(self) / office_free_area(self.object_radius + self.spawn_margin)

    @property
    def total_objects(self) -> int:
        scale = self.count_scale
        if self.n_objects is not None:
            return round(self.n_objects * scale)
        return round(self.n_targets * scale) + round(self.n_obstacles * scale)

    @property
    def num_targets(self) -> int:
        """How many object slots are targets (with `random_types`, the types drawn at the first spawn instead)."""
        if self.n_objects is not None:
            return round(self.total_objects * self.target_fraction)
        return round(self.n_targets * self.count_scale)

    @property
    def diagonal(self) -> float:
        """The world's diagonal."""
        return math.hypot(self.width, self.height)

    @property
    def terminal_speed(self) -> float:
        """Speed the robot reaches holding one action: a * damping / (1 - damping)."""
        return self.accel * self.damping / (1 - self.damping)


def _merge(base: Any, overrides: dict[str, Any], prefix: str = "") -> Any:
    """Return a copy of dataclass `base` with nested `overrides` applied; unknown keys are errors."""
    known = {f.name: f for f in fields(base)}
    changes = {}
    for key, value in overrides.items():
        if key not in known:
            raise ConfigError(f"{prefix}{key}: unknown field (known: {', '.join(sorted(known))})")
        current = getattr(base, key)
        if is_dataclass(current) and isinstance(value, dict):
            value = _merge(current, value, f"{prefix}{key}.")
        changes[key] = value
    return replace(base, **changes)


PRESETS: dict[str, ScenarioConfig] = {}  # the one definition of the presets: `qnav.cli` makes them Hydra's `scenario`
# group (`qnav train scenario=stationary`), docs/world.md's table describes them


def _preset(config: ScenarioConfig) -> ScenarioConfig:
    PRESETS[config.name] = config
    return config


# The paper's experiment 1: the office, 60 stationary objects (30 targets, 30 obstacles); contact ends the episode.
_preset(
    ScenarioConfig(
        name="stationary",
        n_targets=30,
        n_obstacles=30,
        object_speed=0.0,
        reward=RewardConfig(safety_penalty=0.1),
    )
)
# The paper's experiment 2: the office, 50 moving objects (25 targets, 25 obstacles, per-axis speed up to 2.5).
_preset(
    ScenarioConfig(
        name="dynamic", n_targets=25, n_obstacles=25, object_speed=2.5, reward=RewardConfig(safety_penalty=0.1)
    )
)
# The original REINFORCEjs WaterWorld, number for number: an open 700 x 500 box, 50 items of random type, clamped
# borders, trickle refill and ageing, the demo's eyes and item test, raw velocities, +1 / -1 only.
_preset(
    ScenarioConfig(
        name="waterworld",
        layout=Layout.open,
        boundary=Boundary.clamp,
        n_targets=None,
        n_obstacles=None,
        n_objects=50,
        target_fraction=0.5,
        random_types=True,
        object_speed=2.5,
        spawn_margin=10.0,
        robot_start=[300.0, 300.0],
        obstacle_contact=ObstacleContact.respawn,
        respawn=Respawn.waterworld,
        max_steps=None,
        sensor=SensorConfig(
            angle_step=0.21,
            direction=RayDirection.sin_cos,
            circle_range=CircleRange.waterworld,
            normalize_velocity=False,
        ),
        reward=RewardConfig(),
    )
)
# The goal task: start at a random free pose, reach a goal out of sight (through a doorway) within 500 steps among
# 20 obstacles, still or moving at up to 2.5 per tick and axis; contact ends the episode. The goal shows on the
# laser as a target; progress pays about +1 over a typical path.
for _name, _speed in (("office_goal_static", 0.0), ("office_goal_dynamic", 2.5)):
    _preset(
        ScenarioConfig(
            name=_name,
            task=Task.goal,
            n_targets=0,
            n_obstacles=20,
            object_speed=_speed,
            max_steps=500,
            reward=RewardConfig(safety_penalty=0.1, goal=1.0, progress=0.002),
        )
    )


def make_scenario(scenario: str | ScenarioConfig = "dynamic", **overrides: Any) -> ScenarioConfig:
    """A preset by name (or a given config) with nested overrides, e.g. `sensor={"n_rays": 16}`."""
    if isinstance(scenario, str):
        if scenario not in PRESETS:
            raise ConfigError(f"scenario: unknown preset {scenario!r} (choose from {', '.join(PRESETS)})")
        scenario = PRESETS[scenario]
    scenario = copy.deepcopy(scenario)
    return _merge(scenario, overrides) if overrides else scenario

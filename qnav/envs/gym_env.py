"""Gymnasium adapters over the same simulator: one robot (`qnav/Navigation-v0`) and a vector env of B."""

from __future__ import annotations

import dataclasses
import math
import sys
import time
import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv

from qnav.envs.render import render_world
from qnav.sim import ScenarioConfig, StepOutput, World, aot, make_scenario, native_tick
from qnav.sim.config import CircleRange


def observation_space(scenario: ScenarioConfig) -> spaces.Box:
    """Ranges in [0, 1]; velocities bounded by the fastest they can be (x sqrt 2 for diagonal bounces; still
    objects' velocities, always 0, get the normalised bound: no bound has zero width, and the office presets share
    one space); the goal
    inputs' cos and sin in [-1, 1], their distance in [0, 1].

    The demo's item test reports |up - p1|, which can pass the ray's end by up to two radii sideways.
    """
    sensor, radius = scenario.sensor, scenario.object_radius
    far = (
        1.0
        if sensor.circle_range is CircleRange.surface
        else math.hypot(sensor.max_range + 2 * radius, 2 * radius) / sensor.max_range
    )
    normalise, speed = sensor.normalize_velocity, scenario.object_speed
    # still objects sense 0, inside the moving presets' bounds: one space for both, and no zero-width bound
    sensed = math.sqrt(2) * (1.0 if normalise or speed == 0 else speed)
    own = 1.0 if normalise else scenario.terminal_speed
    per_ray = np.array([1, far, far, sensed, sensed], dtype=np.float32)
    goal = [1.0, 1.0, 1.0] if sensor.goal_inputs else []
    high = np.concatenate([np.tile(per_ray, sensor.n_rays), [own, own], goal]).astype(np.float32)
    low = -high
    low[: 5 * sensor.n_rays].reshape(-1, 5)[:, :3] = 0
    if sensor.goal_inputs:
        low[-1] = 0  # the distance
    return spaces.Box(low, high, dtype=np.float32)


def scenario_of(scenario: str | ScenarioConfig, overrides: dict[str, Any]) -> ScenarioConfig:
    """The scenario with field overrides; a keyword that is no scenario field is a `TypeError`, as for any
    Python callable (TorchRL's `GymEnv` passes `frameskip` and retries without it only on a `TypeError`)."""
    fields = set(ScenarioConfig.__dataclass_fields__)
    for key in overrides:
        if key not in fields:  # Python's own wording, which TorchRL matches
            raise TypeError(f"got an unexpected keyword argument '{key}' (not a field of the scenario)")
    return make_scenario(scenario, **overrides)


INFO = ("caught", "contacts", "clearance", "wall_contact")  # a step's info: StepOutput's events


def start_seed(seed: int) -> int:
    """The world seed a single env's `reset(seed=seed)` starts its world from (its `np_random`'s first draw)."""
    return int(seeding.np_random(seed)[0].integers(0, 2**62))


def with_time_limit(spec: EnvSpec | None, env: NavigationGymEnv | NavigationVectorEnv) -> EnvSpec | None:
    """`spec` with the world's own time limit as `max_episode_steps`: Gymnasium's `make` stores None there, the
    id being registered without a `TimeLimit` (the world ends episodes itself, and a continuing one never)."""
    if spec is None or spec.max_episode_steps is not None:
        return spec
    return dataclasses.replace(spec, max_episode_steps=env.scenario.max_steps)


def _reset_mask(mask: Any, num_envs: int) -> np.ndarray | None:
    """`options["reset_mask"]` checked as Gymnasium's own vector envs check it."""
    if mask is None:
        return None
    if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (num_envs,):
        raise TypeError(f"options['reset_mask']: a numpy bool array of shape ({num_envs},), got {mask!r}")
    if not mask.any():
        raise ValueError("options['reset_mask']: at least one world to reset, got none")
    return mask


def _info(out: StepOutput, i: int | slice) -> dict[str, Any]:
    return {key: getattr(out, key)[i].cpu().numpy() for key in INFO}


EAGER = (
    "qnav: gym.make('qnav/Navigation-v0') steps this world as eager torch ops, about 700 steps/s: qnav's C kernels "
    "need a C compiler (cc, gcc or $CC) and a scenario without object collisions or social force; "
    "compile_sim=True steps about 7,600/s after a one-time build of 1-1.5 minutes (then cached, and used by default); "
    "compile_sim=False: no warning"
)


def ticks_natively(world: World) -> bool:
    """Whether an uncompiled `world` ticks with the C kernels: the physics and the reading."""
    return world.fused_reading and isinstance(world.graphs.advance, native_tick.Advance)


COMPILING = (
    "qnav: compiling the simulator for {} worlds of scenario {!r} (torch.compile: the resets' graphs now, the "
    "tick's on the first step; up to 1-1.5 minutes on an idle core with a cold inductor cache, seconds from a warm "
    "one, or where C kernels tick the worlds)"
)


def single_world(scenario: ScenarioConfig, device: str, compile_sim: bool | None) -> World:
    """The single-robot env's world; `compile_sim=None` compiles where the scenario's package is already built.
    Uncompiled, it ticks with the C kernels (`World(native_kernels=True)`: the physics of `qnav.sim.native_tick`,
    the reading of `qnav.sim.native`), some 900 small torch ops a tick fewer; where they cannot run (no C compiler,
    object collisions, social force), as eager torch ops, and the default says so once.

    A build says what it does and how long it usually takes, since it is silent for a minute or more."""
    package = aot.cache_path(repr(scenario)) if torch.device(device).type == "cpu" else None  # the key World uses
    default = compile_sim is None
    if default:
        compile_sim = package is not None and package.exists()
    if not compile_sim or package is None or package.exists():
        world = World(scenario, 1, device=device, seed=0, compile=compile_sim, native_kernels=True)
        if default and not compile_sim and not ticks_natively(world):
            warnings.warn(EAGER, UserWarning, stacklevel=4)
        return world
    print(
        f"qnav: building the compiled tick of scenario {scenario.name!r} for this CPU and torch (once per scenario "
        f"and simulator version; 1-1.5 minutes on an idle core, several on a busy one), cached as {package}",
        file=sys.stderr,
        flush=True,
    )
    start = time.perf_counter()
    world = World(scenario, 1, device=device, seed=0, compile=True)
    print(f"qnav: built in {time.perf_counter() - start:.0f} s", file=sys.stderr, flush=True)
    return world


class NavigationGymEnv(gym.Env):
    """One robot in one world of a qnav scenario: `gym.make("qnav/Navigation-v0", scenario="dynamic")`.

    ## Description

    A holonomic robot in a 2D world (700 x 500 px; the `office` layout adds two three-walled rooms) among red
    obstacles and blue targets, both moving in the `dynamic` preset. It senses them with a 360° laser and should
    catch targets and keep its distance from obstacles: the task of *An efficient navigation framework for
    autonomous mobile robots in dynamic environments using learning algorithms*. The env steps one world of
    `qnav.sim.World`, the simulator every qnav tool uses; docs/world.md gives all its rules. Units: px and ticks
    (one step is one tick); y grows downwards, as on a screen. Numbers below are the presets' defaults.

    ## Action Space

    `Discrete(4)`. An action changes the robot's velocity by `accel` (1 px/tick) along one axis; the velocity is
    then multiplied by `damping` (0.95) and the robot moves. Holding an action settles that component at the
    terminal speed accel * damping / (1 - damping) = 19 px/tick.

    | Num | Action   | Velocity change         |
    |-----|----------|-------------------------|
    | 0   | left     | vx -= accel             |
    | 1   | right    | vx += accel             |
    | 2   | forward  | vy -= accel (up)        |
    | 3   | backward | vy += accel (down)      |

    ## Observation Space

    `Box(low, high, (5 * n_rays + 2,), float32)`: 152 values with the presets' 30 rays (3 more with the goal
    inputs, below). Ray k (at k * 12° from +x towards +y) gives the five values at indices 5k to 5k + 4; the
    robot's own velocity takes the next two. A ray reports only the first thing it meets within
    `sensor.max_range` (120 px): a wall, a target or an obstacle (a wall wins a tie); with nothing in range its
    three ranges are 1.

    | Index  | Observation     | Min | Max | Value                                                          |
    |--------|-----------------|-----|-----|----------------------------------------------------------------|
    | 5k     | wall_range      | 0   | 1   | distance / max_range if the ray's first hit is a wall, else 1  |
    | 5k + 1 | target_range    | 0   | 1   | distance / max_range if it is a target, else 1                 |
    | 5k + 2 | obstacle_range  | 0   | 1   | distance / max_range if it is an obstacle, else 1              |
    | 5k + 3 | sensed_vx       | -√2 | √2  | the hit object's vx / object_speed; 0 for a wall or nothing    |
    | 5k + 4 | sensed_vy       | -√2 | √2  | the hit object's vy / object_speed; 0 for a wall or nothing    |
    | 150    | robot vx        | -1  | 1   | the robot's vx / terminal speed (19 px/tick)                   |
    | 151    | robot vy        | -1  | 1   | the robot's vy / terminal speed                                |
    | 152    | beacon_cos      | -1  | 1   | goal inputs only: cos of the bearing to the goal (or waypoint) |
    | 153    | beacon_sin      | -1  | 1   | goal inputs only: sin of that bearing (from +x towards +y)     |
    | 154    | beacon_distance | 0   | 1   | goal inputs only: the distance to it / goal_range (860), <= 1  |

    The velocities are scaled so with `sensor.normalize_velocity=True` (the default): an object's components
    start within [-1, 1], and a bounce off a corner can turn one up to √2; still objects (`object_speed=0`)
    read 0. With `normalize_velocity=False` (the `waterworld` preset) they are raw px/tick, within √2 x
    object_speed and the terminal speed. Ranges are exact distances to a circle's surface (0 from inside it);
    with `sensor.circle_range="waterworld"` (the demo's item test) a target or obstacle range can pass 1 a
    little. In the goal task, `sensor={"goal_inputs": True}` appends the last three (off by default): the
    bearing and distance of the goal, or of the planner's waypoint when one guides (`World.attach`); on the
    point itself the cos and sin read 0. `observation_space` holds the exact bounds of the scenario given.

    ## Rewards

    Each step pays `reward.target` (+1) per target caught and `reward.obstacle` (-1) per obstacle touched (the
    robot touches an object when their surfaces overlap), `reward.step` (0) every tick and `reward.wall` (0) in a
    tick with a wall contact, less a safety penalty k * (1 - max(c, 0) / safety_distance) while the clearance c to
    the nearest obstacle is below `safety_distance` (15 px); k is `reward.safety_penalty` (0.1 in the paper's
    presets, 0 in `waterworld`). The goal task adds `reward.goal` (+1) on reaching the goal and `reward.progress`
    (0.002) per px gained towards the point shown (lost when moving away). A caught target respawns (`respawn`).

    ## Starting State

    The robot at rest, at a uniformly random position at least `robot_radius + spawn_margin` (20 px) from every
    wall (`robot_start`: a fixed one). Each object at a uniformly random position whose centre keeps 20 px from
    every wall and whose surface keeps `spawn_margin` (10 px) from the robot's (objects may overlap each other),
    each velocity component uniform in [-object_speed, object_speed] (2.5 px/tick in `dynamic`). In the goal
    task, a goal at least `goal_min_distance` (250 px) away, behind an inner wall (`goal_behind_wall`).
    `reset(seed=...)` seeds the world's own generator from the env's `np_random`.

    ## Episode End

    - Termination: an obstacle contact where `obstacle_contact` is `terminate` (the paper's presets; in
      `waterworld` the obstacle respawns and the episode goes on), or reaching the goal in the goal task.
    - Truncation: the episode reaches `max_steps` ticks (1000; 500 in the goal presets) without terminating in
      that tick. With `max_steps=None` (`waterworld`) it never ends: a continuing task. The world keeps the time
      limit itself; the id is registered without Gymnasium's `TimeLimit`.

    `info` holds the ground truth the metrics use: after `reset`, `clearance` (px); after `step`, `caught` and
    `contacts` (counts this tick), `clearance` (px, at the event check) and `wall_contact`.

    ## Arguments

    ```python
    gym.make("qnav/Navigation-v0", scenario="dynamic", render_mode=None, device="cpu", compile_sim=None, **overrides)
    ```

    - `scenario`: a preset (`stationary`, `dynamic`, `waterworld`, `office_goal_static`, `office_goal_dynamic`)
      or a `qnav.sim.ScenarioConfig`.
    - `render_mode`: `"rgb_array"`: `render()` returns a top-down RGB picture of the world.
    - `device`: the torch device the world's tensors live on.
    - `compile_sim`: run the simulator's tick compiled, on the CPU as an AOTInductor package (built once per
      scenario, CPU, torch and simulator version: one to one and a half minutes on an idle core, then cached under
      inductor's cache directory, `/tmp/torchinductor_<user>`) and its resets as `torch.compile`d graphs.
      `None` (the default): compiled where this scenario's package is already built, else uncompiled (and a
      warning says so once where the C kernels cannot run). `False`: uncompiled: the tick by the C kernels of
      `qnav.sim.native_tick` (the physics) and `qnav.sim.native` (the reading), built once per machine in about a
      second by the system's C compiler, within float32 rounding of the eager torch tick (tests/test_raycast.py);
      without a C compiler, or with object collisions or social force, eager torch ops (about 700 steps/s).

    Which call gives which speed (one robot, `dynamic`, one CPU thread; BENCHMARKS.md, sessions 7 and 19: the
    uncompiled 5,100 at load 3.5 and 8,300 at load 1.1; the package's tick 7,200 at load 3):

    | call | first start | later starts | steps/s |
    |---|---|---|---|
    | `gym.make(id)`, no package built yet | about 1.5 s (the C kernels, once per machine) | instant | 5,000-8,000 |
    | `gym.make(id, compile_sim=True)` | builds the package: 1-1.5 min | about 6 s | about 7,600 |
    | `gym.make(id)`, the package built | about 6 s | about 6 s | about 7,600 |
    | `gym.make(id, compile_sim=False)` | about 1.5 s (the C kernels, once per machine) | instant | 5,000-8,000 |
    - `**overrides`: scenario fields, e.g. `n_obstacles=40`, nested ones as dicts (`sensor={"n_rays": 16}`);
      a keyword that is no field raises `TypeError`.

    `gym.make_vec("qnav/Navigation-v0", num_envs=B, vectorization_mode="vector_entry_point")` steps B worlds as
    one batch: `NavigationVectorEnv`.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        scenario: str | ScenarioConfig = "dynamic",
        render_mode: str | None = None,
        device: str = "cpu",
        compile_sim: bool | None = None,
        **overrides: Any,
    ) -> None:
        self.scenario = scenario_of(scenario, overrides)
        self.render_mode = render_mode
        self.observation_space = observation_space(self.scenario)
        self.action_space = spaces.Discrete(4)
        self.world = single_world(self.scenario, device, compile_sim)
        self._action = torch.zeros(1, dtype=torch.long)  # refilled each step: a step's Python costs count at B = 1

    spec = property(lambda self: self._spec, lambda self, spec: setattr(self, "_spec", with_time_limit(spec, self)))
    _spec: EnvSpec | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        world_seed = int(self.np_random.integers(0, 2**62))
        obs = self.world.reset(seed=world_seed)
        return obs[0].cpu().numpy(), {"clearance": float(self.world.clearance()[0])}

    def step(self, action):
        out = self.world.step(self._action.fill_(int(action)))
        info = {key: getattr(out, key).item() for key in INFO}
        return out.obs[0].cpu().numpy(), out.reward.item(), out.terminated.item(), out.truncated.item(), info

    def render(self):
        return render_world(self.world, 0)


class NavigationVectorEnv(VectorEnv):
    """B robots in B worlds stepped as one batch: `gym.make_vec("qnav/Navigation-v0", num_envs=B)`.

    The vector API as Gymnasium defines it for same-step autoreset (`metadata["autoreset_mode"]`):
    - `step`: a world whose episode ended starts a new one in the same step; its last observation is
      `info["final_obs"]` and its last step's info `info["final_info"]`, where `info["_final_obs"]` and
      `info["_final_info"]` are true (the arrays hold every world's; read only those rows). `info` itself holds
      every world's `caught`, `contacts`, `clearance` and `wall_contact` of this step.
    - `reset(seed=s)`: one generator seeded from `s` starts the whole batch (fast at any B);
      `reset(seed=[s0, s1, ...])`: world i starts as `gym.make(id).reset(seed=si)` would (a None: at random),
      one world after another, and the batch's later draws come from a generator seeded by the whole list.
    - `reset(options={"reset_mask": mask})`: only the worlds where the (B,) bool array is true start anew.
    - `max_episode_steps=N` sets the scenario's `max_steps`; `spec.max_episode_steps` reads the world's limit.

    Uncompiled (the default), the tick runs by the C kernels, as in the single env (eager torch ops where they
    cannot run); `compile_sim=True` compiles the rest with `torch.compile` (up to 1-1.5 minutes with a cold
    inductor cache: 72 s for 4 worlds, 6 s for 64, whose physics and reading are C kernels; it says so, and how
    long it took).
    """

    metadata = {"render_modes": ["rgb_array"], "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(
        self,
        num_envs: int,
        scenario: str | ScenarioConfig = "dynamic",
        device: str = "cpu",
        compile_sim: bool = False,
        render_mode: str | None = "rgb_array",
        max_episode_steps: int | None = None,
        **overrides: Any,
    ) -> None:
        if max_episode_steps is not None:
            overrides["max_steps"] = max_episode_steps
        self.scenario = scenario_of(scenario, overrides)
        self.num_envs = num_envs
        self._compiling_since = None  # when compiling: the start, until the first step has built the tick's graphs
        if compile_sim:  # silent otherwise for a minute or more
            print(COMPILING.format(num_envs, self.scenario.name), file=sys.stderr, flush=True)
            self._compiling_since = time.perf_counter()
        self.world = World(self.scenario, num_envs, device=device, seed=0, compile=compile_sim, native_kernels=True)
        self.single_observation_space = observation_space(self.scenario)
        self.single_action_space = spaces.Discrete(4)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)
        self.render_mode = render_mode
        self.autoreset_mode = AutoresetMode.SAME_STEP  # where TorchRL's GymWrapper looks for it

    spec = property(lambda self: self._spec, lambda self, spec: setattr(self, "_spec", with_time_limit(spec, self)))
    _spec: EnvSpec | None = None

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        mask = _reset_mask((options or {}).get("reset_mask"), self.num_envs)
        if seed is None or isinstance(seed, int):
            super().reset(seed=seed)
            world_seed = int(self.np_random.integers(0, 2**62))
            self.world.reset(None if mask is None else torch.as_tensor(mask), seed=world_seed)
        else:
            self._reset_each(list(seed), mask)
        return self.world.obs.cpu().numpy(), {"clearance": self.world.clearance().cpu().numpy()}

    def _reset_each(self, seeds: list[int | None], mask: np.ndarray | None) -> None:
        """World i starts from seeds[i] as a single env's reset would; then one generator for the batch."""
        if len(seeds) != self.num_envs:
            raise ValueError(f"seed: a list of {self.num_envs} seeds (one per world), got {len(seeds)}")
        seeds = [int(self.np_random.integers(0, 2**62)) if s is None else s for s in seeds]
        one = torch.zeros(self.num_envs, dtype=torch.bool)
        for i in np.flatnonzero(mask) if mask is not None else range(self.num_envs):
            one[i] = True
            self.world.reset(one, seed=start_seed(seeds[i]))
            one[i] = False
        self.world.generator.manual_seed(int(np.random.SeedSequence(seeds).generate_state(1, np.uint64)[0] >> 2))

    def step(self, actions):
        out = self.world.step(torch.as_tensor(np.asarray(actions)))
        if self._compiling_since is not None:
            print(f"qnav: compiled in {time.perf_counter() - self._compiling_since:.0f} s", file=sys.stderr, flush=True)
            self._compiling_since = None
        done = out.terminated | out.truncated
        info = _info(out, slice(None))
        if bool(done.any()):
            ended = done.cpu().numpy()
            info["final_info"] = info | {f"_{key}": ended for key in INFO}
            info["_final_info"] = ended
            info["final_obs"], info["_final_obs"] = out.obs.cpu().numpy(), ended
            self.world.reset(done)
        return (
            self.world.obs.cpu().numpy(),
            out.reward.cpu().numpy(),
            out.terminated.cpu().numpy(),
            out.truncated.cpu().numpy(),
            info,
        )

    def render(self):
        return render_world(self.world, 0)

"""Batched evaluation rollouts: per-step records of the ground truth, whole episodes, figures with t intervals."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import pandas as pd
import torch
from tqdm import tqdm

from qnav.baselines import Policy
from qnav.eval import protocol
from qnav.eval.metrics import collision_index, step_figures, with_intervals
from qnav.planning import GeodesicLength
from qnav.sim import ScenarioConfig, World
from qnav.sim.config import Task
from qnav.sim.layouts import wall_segments

GuideFactory = Callable[[World], Any]  # world -> a guide with update(world), e.g. qnav.planning.Guide
EVAL_SEED_OFFSET = 1_000_000  # evaluation worlds are seeded from here on; training seeds stay below


@dataclass
class Recording:
    """World 0's first episode (or its first `max_steps` ticks): what the pictures are drawn from."""

    steps: pd.DataFrame  # step, clearance, ci, caught, contacts, robot_x, robot_y
    walls: np.ndarray  # (S, 4)
    objects: list[np.ndarray] = field(default_factory=list)  # per step (N, 4): x, y, is_target, alive
    frames: list[np.ndarray] = field(default_factory=list)  # rendered RGB frames for the GIF
    goal: tuple[float, float] | None = None  # the goal task's goal in that episode


@dataclass
class Evaluation:
    figures: dict[str, float]  # means over seeds with *_ci95 half-widths and *_n, extremes as extremes
    per_seed: list[dict[str, float]]
    steps: pd.DataFrame  # one row per world and tick
    episodes: pd.DataFrame  # one row per counted episode
    recording: Recording | None
    seeds: tuple[int, ...] = ()

    def seed_table(self) -> pd.DataFrame:
        """One row per evaluation seed with its figures: what the intervals are computed from (`seeds.csv`)."""
        return pd.DataFrame([{"seed": s, **f} for s, f in zip(self.seeds, self.per_seed, strict=True)])


STEADY_STATE_BURN_IN = protocol.BURN_IN  # ticks a continuing scenario's item population needs to settle
STEADY_STATE_TICKS = protocol.MIN_TICKS  # the fewest robot-ticks a continuing scenario is measured over


def measurement_window(
    scenario: ScenarioConfig,
    num_envs: int,
    steps: int,
    n_seeds: int,
    burn_in: int | None = None,
    min_ticks: int = STEADY_STATE_TICKS,
) -> tuple[int, int]:
    """(burn-in, recorded ticks per world) under metrics.md's steady-state rule: a continuing scenario discards
    `STEADY_STATE_BURN_IN` ticks (unless `burn_in` says otherwise) and is measured over at least `min_ticks`
    robot-ticks over all seeds; an episodic one starts at the reset and keeps `steps`."""
    if scenario.max_steps is not None:
        return (burn_in or 0), steps
    burn_in = STEADY_STATE_BURN_IN if burn_in is None else burn_in
    return burn_in, max(steps, -(-min_ticks // (num_envs * n_seeds)))


@torch.no_grad()
def rollout(
    scenario: ScenarioConfig,
    policy: Policy,
    num_envs: int,
    steps: int,
    seed: int,
    device: str = "cpu",
    burn_in: int = 0,
    record: int = 0,
    frame_every: int = 0,
    compile: bool = False,
    guide: GuideFactory | None = None,
    on_tick: Callable[[bool], object] | None = None,
    planner: Callable[[World], Policy] | None = None,
) -> tuple[pd.DataFrame, Recording | None]:
    """`steps` recorded ticks (after `burn_in` unrecorded ones) in `num_envs` worlds seeded `EVAL_SEED_OFFSET + seed`.

    A continuing scenario starts with random item ages, so that worlds reset together do not age in step
    (metrics.md). `guide(world)` builds a guide the world runs before each reading (`World.attach`: the goal
    task's waypoints). `planner(world)`, when given, is the policy instead: a privileged one that reads the world
    it is built on (`qnav.planning.chase_oracle`). See `record_rollout` for what is recorded.
    """
    if scenario.max_steps is None:
        scenario = replace(scenario, random_initial_age=True)
    world = World(scenario, num_envs, device=device, seed=EVAL_SEED_OFFSET + seed, compile=compile)
    if guide is not None:
        world.attach(guide(world))
    if planner is not None:
        policy = planner(world)
    goal_task, episodic = scenario.task is Task.goal, scenario.max_steps is not None
    geodesic = GeodesicLength(wall_segments(scenario), scenario.robot_radius) if goal_task else None
    frame, recording = record_rollout(
        world,
        policy,
        steps,
        burn_in,
        scenario.safety_distance,
        goal_task,
        episodic,
        record,
        frame_every,
        on_tick,
        geodesic,
    )
    frame["seed"] = seed
    return frame, recording


def record_rollout(
    world,
    policy: Policy,
    steps: int,
    burn_in: int = 0,
    safety_distance: float = 15.0,
    goal_task: bool = False,
    episodic: bool = True,
    record: int = 0,
    frame_every: int = 0,
    on_tick: Callable[[bool], object] | None = None,
    geodesic: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None = None,
) -> tuple[pd.DataFrame, Recording | None]:
    """Step `world` (a `World`, or anything with its `obs`, `step`, `reset` and `robot_pos`) and record the
    ground truth, one row per world and tick.

    The window is the `steps` ticks after `burn_in`. With `episodic`, whole-episode accounting (metrics.md):
    an episode counts if it started inside the window, and the worlds run on past it until every counted
    episode has ended (by termination or by truncation at `max_steps`); rows past the window are kept only
    for counted episodes. Columns `in_window` and `counted` say which rows are which. `record` > 0 keeps world
    0's first episode (at most `record` ticks) with object positions, and every `frame_every`-th tick a frame.
    `on_tick(run_on)` is called after each tick (a progress bar's update), `run_on` true for those past the
    window, which no total foresees. Column `moved` is how far the robot went in the tick. The goal task records
    whether the goal was `reached` and, with `geodesic(starts, goals)` (e.g. `qnav.planning.GeodesicLength`),
    each counted episode's shortest length.
    """
    num_envs = world.obs.shape[0]
    tick = on_tick or (lambda run_on: None)
    for _ in range(burn_in):
        out = world.step(policy(world.obs))
        world.reset(out.terminated | out.truncated)
        tick(False)
    episode = torch.zeros(num_envs, dtype=torch.long, device=world.device)  # episodes ended per world
    counted = torch.full((num_envs,), burn_in == 0, dtype=torch.bool, device=world.device)  # started in window
    keys = ["clearance", "caught", "contacts", "reward", "moved", "done", "episode", "counted", "world", "step"]
    keys += ["reached"] if goal_task else []
    keys += ["geodesic"] if goal_task and geodesic is not None else []
    flow = not episodic and hasattr(world, "obj_alive")  # a continuing world's item accounting (metrics.md)
    keys += list(ITEM_FLOW) if flow else []
    columns: dict[str, list[np.ndarray]] = {k: [] for k in keys}
    worlds = torch.arange(num_envs, device=world.device)

    def measure(shortest: torch.Tensor, new: torch.Tensor) -> torch.Tensor:
        """The geodesic lengths with those of the episodes starting in worlds `new` (counted ones) filled in: a
        new tensor, since the rows recorded so far share memory with the old one."""
        if geodesic is None or not bool(new.any()):
            return shortest
        shortest = shortest.clone()
        shortest[new] = geodesic(world.robot_pos[new], world.goal[new])
        return shortest

    shortest = measure(torch.full((num_envs,), float("nan"), device=world.device), counted)
    recording = None
    if record:
        from qnav.envs.render import render_world

        recording = Recording(
            steps=pd.DataFrame(), walls=torch.cat([world.seg_a, world.seg_a + world.seg_e], -1).cpu().numpy()
        )
        if goal_task:
            recording.goal = tuple(world.goal[0].tolist())
        rows: list[dict] = []
    t = 0
    while t < steps or (episodic and bool(counted.any())):
        before = world.robot_pos.clone()
        items = (world.obj_alive.clone(), world.obj_target.clone(), world.obj_age.clone()) if flow else None
        out = world.step(policy(world.obs))
        done = out.terminated | out.truncated
        values = {
            "clearance": out.clearance,
            "caught": out.caught,
            "contacts": out.contacts,
            "reward": out.reward,
            "moved": (world.robot_pos - before).norm(dim=-1),
            "done": done,
            "episode": episode,
            "counted": counted,
            "world": worlds,
            "step": torch.full_like(worlds, t + 1),
        }
        if goal_task:
            values["reached"] = out.reached
            values |= {"geodesic": shortest} if geodesic is not None else {}
        if flow:
            values |= item_flow(world, *items, out)
        tick(t >= steps)
        keep = None if t < steps else counted  # past the window: the counted episodes' rows only
        for key, value in values.items():
            columns[key].append((value if keep is None else value[keep]).cpu().numpy())
        if recording is not None and len(rows) < record and int(episode[0]) == 0:
            clearance = float(out.clearance[0])
            rows.append(
                {
                    "step": t + 1,
                    "clearance": clearance,
                    "ci": collision_index(clearance, safety_distance),
                    "caught": int(out.caught[0]),
                    "contacts": int(out.contacts[0]),
                    "robot_x": float(world.robot_pos[0, 0]),
                    "robot_y": float(world.robot_pos[0, 1]),
                }
            )
            recording.objects.append(
                torch.cat([world.obj_pos[0], world.obj_target[0, :, None], world.obj_alive[0, :, None]], -1)
                .cpu()
                .numpy()
            )
            if frame_every and t % frame_every == 0:
                recording.frames.append(render_world(world, 0))
        t += 1
        episode = episode + done.long()
        counted = torch.where(done, t < steps, counted)  # the next episode starts at tick t + 1
        if bool(done.any()):
            world.reset(done)
            shortest = measure(shortest, done & counted)
    if recording is not None:
        recording.steps = pd.DataFrame(rows)
    frame = pd.DataFrame({key: np.concatenate(values) for key, values in columns.items()})
    frame["in_window"] = frame["step"] <= steps
    frame["episode"] = frame["world"] * 1_000_000 + frame["episode"]  # unique per world and episode
    return frame, recording


ITEM_FLOW = ("targets_added", "obstacles_added", "targets_aged", "obstacles_aged")


def item_flow(world, alive, target, age, out) -> dict[str, torch.Tensor]:
    """Per world, the items this tick added and aged out (removed other than by the robot), by kind; a slot
    removed and refilled in the same tick shows as an age reset."""
    renewed = world.obj_alive & alive & (world.obj_age < age)
    removed, added = alive & (~world.obj_alive | renewed), world.obj_alive & (~alive | renewed)
    return {
        "targets_added": (added & world.obj_target).sum(-1),
        "obstacles_added": (added & ~world.obj_target).sum(-1),
        "targets_aged": (removed & target).sum(-1) - out.caught,
        "obstacles_aged": (removed & ~target).sum(-1) - out.contacts,
    }


def evaluate(
    scenario: ScenarioConfig,
    policy: Policy,
    num_envs: int = protocol.NUM_ENVS,
    steps: int = protocol.STEPS,
    seeds: tuple[int, ...] = protocol.TRAINING_EVAL_SEEDS,
    device: str = "cpu",
    burn_in: int | None = None,
    record: int = 0,
    frame_every: int = 0,
    compile: bool = False,
    guide: GuideFactory | None = None,
    min_ticks: int = STEADY_STATE_TICKS,
    steady_state: bool = True,
    progress: str | None = None,
    planner: Callable[[World], Policy] | None = None,
) -> Evaluation:
    """Figures of metrics.md over `seeds` (each an independent batch of worlds) with 95% t intervals.

    A continuing scenario is measured at steady state (`measurement_window`: a burn-in, at least `min_ticks`
    robot-ticks) unless `steady_state` is false (a quick look from the reset, not to be logged as the figure).
    The figures include `burn_in` and `robot_ticks` (window ticks over all seeds). `progress`: a progress bar
    over the ticks, with this label."""
    from qnav.eval.metrics import episode_table

    if steady_state:
        burn_in, steps = measurement_window(scenario, num_envs, steps, len(seeds), burn_in, min_ticks)
    burn_in = burn_in or 0
    frames, per_seed, recording = [], [], None
    total = len(seeds) * (burn_in + steps)
    bar = tqdm(total=total, desc=progress, unit="tick", disable=progress is None, leave=False)

    def tick(run_on: bool) -> None:
        if run_on:  # whole episodes: the ticks past the window, until the episodes started in it end
            bar.total += 1
        bar.update()

    for i, seed in enumerate(seeds):
        frame, rec = rollout(
            scenario,
            policy,
            num_envs,
            steps,
            seed,
            device,
            burn_in,
            record if i == 0 else 0,
            frame_every,
            compile,
            guide,
            tick,
            planner,
        )
        recording = recording or rec
        per_seed.append(step_figures(frame, scenario.safety_distance))
        frames.append(frame)
    bar.close()
    steps_frame = pd.concat(frames, ignore_index=True)
    episodes = pd.concat([episode_table(f).assign(seed=f["seed"].iloc[0]) for f in frames], ignore_index=True)
    figures = with_intervals(per_seed) | {
        "burn_in": float(burn_in),
        "robot_ticks": float(num_envs * steps * len(seeds)),
    }
    return Evaluation(figures, per_seed, steps_frame, episodes, recording, tuple(seeds))

"""Batched evaluation rollouts: per-step records of the ground truth, figures with 95% intervals over seeds."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import pandas as pd
import torch
from torch import Tensor

from qnav.eval.metrics import collision_index, step_figures, with_intervals
from qnav.sim import ScenarioConfig, World
from qnav.sim.config import Task

Policy = Callable[[Tensor], Tensor]  # observations (B, D) -> actions (B,)
GuideFactory = Callable[[World], Any]  # world -> a planner with update(world), e.g. qnav.planning.Guide
EVAL_SEED_OFFSET = 1_000_000  # evaluation worlds are seeded from here on; training seeds stay below


def random_policy(generator: torch.Generator | None = None) -> Policy:
    def act(observation: Tensor) -> Tensor:
        return torch.randint(0, 4, observation.shape[:1], generator=generator, device=observation.device)

    return act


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
    figures: dict[str, float]  # means over seeds with *_ci95 half-widths
    per_seed: list[dict[str, float]]
    steps: pd.DataFrame  # one row per world and tick
    episodes: pd.DataFrame
    recording: Recording | None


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
) -> tuple[pd.DataFrame, Recording | None]:
    """`steps` recorded ticks (after `burn_in` unrecorded ones) in `num_envs` worlds seeded `EVAL_SEED_OFFSET + seed`.

    `record` > 0 keeps world 0's first episode (at most `record` ticks) with object positions, and every
    `frame_every`-th tick a rendered frame. A continuing scenario starts with random item ages, so that worlds
    reset together do not age in step (metrics.md). `guide(world)` builds a planner the world runs before each
    reading (`World.attach`: the goal task's waypoints).
    """
    if scenario.max_steps is None:
        scenario = replace(scenario, random_initial_age=True)
    world = World(scenario, num_envs, device=device, seed=EVAL_SEED_OFFSET + seed, compile=compile)
    if guide is not None:
        world.attach(guide(world))
    for _ in range(burn_in):
        out = world.step(policy(world.obs))
        world.reset(out.terminated | out.truncated)
    episode = torch.zeros(num_envs, dtype=torch.long, device=world.device)  # episodes finished per world
    keys = ["clearance", "caught", "contacts", "reward", "done", "episode"]
    goal_task = scenario.task is Task.goal
    keys += ["reached", "moved"] if goal_task else []
    columns: dict[str, list[np.ndarray]] = {k: [] for k in keys}
    recording = None
    if record:
        from qnav.envs.render import render_world

        recording = Recording(
            steps=pd.DataFrame(), walls=torch.cat([world.seg_a, world.seg_a + world.seg_e], -1).cpu().numpy()
        )
        if goal_task:
            recording.goal = tuple(world.goal[0].tolist())
        rows: list[dict] = []
    for t in range(steps):
        before = world.robot_pos.clone()
        out = world.step(policy(world.obs))
        done = out.terminated | out.truncated
        values = {
            "clearance": out.clearance,
            "caught": out.caught,
            "contacts": out.contacts,
            "reward": out.reward,
            "done": done,
            "episode": episode,
        }
        if goal_task:
            values |= {"reached": out.reached, "moved": (world.robot_pos - before).norm(dim=-1)}
        for key, value in values.items():
            columns[key].append(value.cpu().numpy())
        if recording is not None and len(rows) < record and int(episode[0]) == 0:
            clearance = float(out.clearance[0])
            rows.append(
                {
                    "step": t + 1,
                    "clearance": clearance,
                    "ci": collision_index(clearance, scenario.safety_distance),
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
        episode = episode + done.long()
        if bool(done.any()):
            world.reset(done)
    if recording is not None:
        recording.steps = pd.DataFrame(rows)
    frame = pd.DataFrame({key: np.concatenate(values) for key, values in columns.items()})
    frame["world"] = np.tile(np.arange(num_envs), steps)
    frame["step"] = np.repeat(np.arange(1, steps + 1), num_envs)
    frame["seed"] = seed
    frame["episode"] = frame["world"] * 1_000_000 + frame["episode"]  # unique per world and episode
    return frame, recording


def evaluate(
    scenario: ScenarioConfig,
    policy: Policy,
    num_envs: int = 64,
    steps: int = 1000,
    seeds: tuple[int, ...] = (0, 1, 2),
    device: str = "cpu",
    burn_in: int = 0,
    record: int = 0,
    frame_every: int = 0,
    compile: bool = False,
    guide: GuideFactory | None = None,
) -> Evaluation:
    """Figures of metrics.md over `seeds` (each an independent batch of worlds) with 95% intervals."""
    from qnav.eval.metrics import episode_table

    frames, per_seed, recording = [], [], None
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
        )
        recording = recording or rec
        per_seed.append(step_figures(frame, scenario.safety_distance))
        frames.append(frame)
    steps_frame = pd.concat(frames, ignore_index=True)
    episodes = pd.concat([episode_table(f).assign(seed=f["seed"].iloc[0]) for f in frames], ignore_index=True)
    return Evaluation(with_intervals(per_seed), per_seed, steps_frame, episodes, recording)

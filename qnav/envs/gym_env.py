"""Gymnasium adapters over the same simulator: one robot (`qnav/Navigation-v0`) and a vector env of B."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from qnav.envs.render import render_world
from qnav.sim import ScenarioConfig, StepOutput, World, make_scenario
from qnav.sim.config import CircleRange


def observation_space(scenario: ScenarioConfig) -> spaces.Box:
    """Ranges in [0, 1]; velocities bounded by the fastest they can be (x sqrt 2 for diagonal bounces).

    The demo's item test reports |up - p1|, which can pass the ray's end by up to two radii sideways.
    """
    sensor, radius = scenario.sensor, scenario.object_radius
    far = (
        1.0
        if sensor.circle_range is CircleRange.surface
        else math.hypot(sensor.max_range + 2 * radius, 2 * radius) / sensor.max_range
    )
    normalise = sensor.normalize_velocity
    sensed = math.sqrt(2) * (1.0 if normalise and scenario.object_speed > 0 else scenario.object_speed)
    own = 1.0 if normalise else scenario.terminal_speed
    per_ray = np.array([1, far, far, sensed, sensed], dtype=np.float32)
    high = np.concatenate([np.tile(per_ray, scenario.sensor.n_rays), [own, own]]).astype(np.float32)
    low = -high
    low[: 5 * scenario.sensor.n_rays].reshape(-1, 5)[:, :3] = 0
    return spaces.Box(low, high, dtype=np.float32)


def scenario_of(scenario: str | ScenarioConfig, overrides: dict[str, Any]) -> ScenarioConfig:
    """The scenario with field overrides; a keyword that is no scenario field is a `TypeError`, as for any
    Python callable (TorchRL's `GymEnv` passes `frameskip` and retries without it only on a `TypeError`)."""
    fields = set(ScenarioConfig.__dataclass_fields__)
    for key in overrides:
        if key not in fields:  # Python's own wording, which TorchRL matches
            raise TypeError(f"got an unexpected keyword argument '{key}' (not a field of the scenario)")
    return make_scenario(scenario, **overrides)


def _info(out: StepOutput, i: int | slice) -> dict[str, Any]:
    return {
        "caught": out.caught[i].cpu().numpy(),
        "contacts": out.contacts[i].cpu().numpy(),
        "clearance": out.clearance[i].cpu().numpy(),
        "wall_contact": out.wall_contact[i].cpu().numpy(),
    }


class NavigationGymEnv(gym.Env):
    """One robot in one world of a scenario preset (or config) with field overrides as kwargs."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        scenario: str | ScenarioConfig = "dynamic",
        render_mode: str | None = None,
        device: str = "cpu",
        compile_sim: bool = False,
        **overrides: Any,
    ) -> None:
        self.scenario = scenario_of(scenario, overrides)
        self.render_mode = render_mode
        self.observation_space = observation_space(self.scenario)
        self.action_space = spaces.Discrete(4)
        self.world = World(self.scenario, 1, device=device, seed=0, compile=compile_sim)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        world_seed = int(self.np_random.integers(0, 2**62))
        obs = self.world.reset(seed=world_seed)
        return obs[0].cpu().numpy(), {"clearance": float(self.world.clearance()[0])}

    def step(self, action):
        out = self.world.step(torch.tensor([int(action)]))
        info = {k: v.item() for k, v in _info(out, slice(0, 1)).items()}
        return (
            out.obs[0].cpu().numpy(),
            float(out.reward[0]),
            bool(out.terminated[0]),
            bool(out.truncated[0]),
            info,
        )

    def render(self):
        return render_world(self.world, 0)


class NavigationVectorEnv(VectorEnv):
    """B robots in B worlds stepped as one batch; finished worlds reset in the same step (`final_obs` in info)."""

    metadata = {"render_modes": ["rgb_array"], "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(
        self,
        num_envs: int,
        scenario: str | ScenarioConfig = "dynamic",
        device: str = "cpu",
        compile_sim: bool = False,
        render_mode: str | None = "rgb_array",
        **overrides: Any,
    ) -> None:
        self.scenario = scenario_of(scenario, overrides)
        self.num_envs = num_envs
        self.world = World(self.scenario, num_envs, device=device, seed=0, compile=compile_sim)
        self.single_observation_space = observation_space(self.scenario)
        self.single_action_space = spaces.Discrete(4)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)
        self.render_mode = render_mode
        self.autoreset_mode = AutoresetMode.SAME_STEP  # where TorchRL's GymWrapper looks for it

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        world_seed = int(self.np_random.integers(0, 2**62))
        return self.world.reset(seed=world_seed).cpu().numpy(), {}

    def step(self, actions):
        out = self.world.step(torch.as_tensor(np.asarray(actions)))
        done = out.terminated | out.truncated
        info = _info(out, slice(None))
        if bool(done.any()):
            info["final_obs"] = out.obs.cpu().numpy()
            info["_final_obs"] = done.cpu().numpy()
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

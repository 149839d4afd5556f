"""The paper's Algorithm 1: Q-learning with a table over a coarse discretisation of the laser.

State: direction sector and distance bin of the nearest sensed target and of the nearest sensed obstacle
(or "none seen"), and the sign of the robot's own vx and vy (a dead zone around 0). With 8 sectors and 3
distance bins that is 25 x 25 x 3 x 3 = 5,625 states x 4 actions. Many worlds update the table at once:
the updates that meet in one (state, action) cell are averaged, so the step size stays `alpha`.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file
from torch import Tensor
from tqdm import tqdm

from qnav.agents.brain import BrainMismatchError, observation_layout, recorded_layout
from qnav.agents.config import EpsilonConfig
from qnav.sim import ScenarioConfig, World

TABLE, SPEC = "tabular_q.safetensors", "tabular_q.json"


@dataclass
class TabularSpec:
    direction_bins: int = 8
    distance_bins: int = 3
    velocity_deadzone: float = 0.1  # |v| below this (normalised units) counts as 0

    @property
    def codes(self) -> int:  # per sensed type: sector x distance, plus "none seen"
        return self.direction_bins * self.distance_bins + 1

    @property
    def states(self) -> int:
        return self.codes * self.codes * 9


def discretise(observation: Tensor, n_rays: int, spec: TabularSpec) -> Tensor:
    """The table row (B,) of each observation."""
    rays = observation[:, : 5 * n_rays].reshape(-1, n_rays, 5)
    codes = []
    for slot in (1, 2):  # target, obstacle
        nearest, ray = rays[..., slot].min(dim=-1)
        sector = ray * spec.direction_bins // n_rays
        distance = (nearest * spec.distance_bins).long().clamp_max(spec.distance_bins - 1)
        codes.append(torch.where(nearest < 1, sector * spec.distance_bins + distance, spec.codes - 1))
    own = observation[:, 5 * n_rays : 5 * n_rays + 2]
    velocity = (own > spec.velocity_deadzone).long() - (own < -spec.velocity_deadzone).long() + 1  # 0, 1, 2
    return ((codes[0] * spec.codes + codes[1]) * 3 + velocity[:, 0]) * 3 + velocity[:, 1]


class TabularQ:
    def __init__(self, scenario: ScenarioConfig, spec: TabularSpec | None = None, table: Tensor | None = None) -> None:
        self.spec = spec or TabularSpec()
        self.n_rays = scenario.sensor.n_rays
        self.observation = observation_layout(scenario)
        self.table = table if table is not None else torch.zeros(self.spec.states, 4)

    def states(self, observation: Tensor) -> Tensor:
        return discretise(observation, self.n_rays, self.spec)

    def act(self, observation: Tensor) -> Tensor:
        return self.table[self.states(observation)].argmax(dim=-1)

    def update(self, state, action, reward, next_state, terminal, alpha: float, gamma: float) -> None:
        """Algorithm 1, line 8, for a batch: Q(s,a) += alpha (r + gamma max_a' Q(s',a') - Q(s,a))."""
        target = reward + gamma * (~terminal) * self.table[next_state].max(dim=-1).values
        delta = target - self.table[state, action]
        total = torch.zeros_like(self.table).index_put_((state, action), delta, accumulate=True)
        count = torch.zeros_like(self.table).index_put_((state, action), torch.ones_like(delta), accumulate=True)
        self.table += alpha * total / count.clamp_min(1)

    def save(self, folder: str | Path) -> Path:
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        save_file({"table": self.table.contiguous()}, folder / TABLE)
        (folder / SPEC).write_text(json.dumps({"spec": asdict(self.spec), "observation": self.observation}, indent=2))
        return folder

    @classmethod
    def load(cls, folder: str | Path, scenario: ScenarioConfig) -> TabularQ:
        folder = Path(folder)
        if not (folder / TABLE).exists():
            raise FileNotFoundError(f"no Q-table at {folder}: expected {TABLE} and {SPEC}")
        meta = json.loads((folder / SPEC).read_text())
        agent = cls(scenario, TabularSpec(**meta["spec"]), load_file(folder / TABLE)["table"])
        if recorded_layout(meta["observation"]) != agent.observation:
            raise BrainMismatchError(
                f"the Q-table at {folder} was made for another sensor layout than {scenario.name!r}"
            )
        return agent


def train_tabular(
    scenario: ScenarioConfig,
    schedule: EpsilonConfig,
    total_frames: int,
    num_envs: int = 128,
    alpha: float = 0.1,
    gamma: float = 0.9,
    seed: int = 0,
    spec: TabularSpec | None = None,
    progress: bool = True,
    compile_sim: bool = False,
) -> tuple[TabularQ, list[dict]]:
    """Q-learning with a table on `num_envs` worlds at once; returns the agent and a learning-curve history."""
    generator = torch.Generator().manual_seed(seed)
    world = World(scenario, num_envs, seed=seed, compile=compile_sim)
    agent = TabularQ(scenario, spec)
    state, frames, history = agent.states(world.obs), 0, []
    window = {"reward": 0.0, "caught": 0, "contacts": 0, "frames": 0}
    with tqdm(total=total_frames, unit="frame", unit_scale=True, disable=not progress, desc="tabular_q") as bar:
        while frames < total_frames:
            epsilon = schedule.value(frames)
            greedy = agent.table[state].argmax(dim=-1)
            explore = torch.rand(num_envs, generator=generator) < epsilon
            action = torch.where(explore, torch.randint(0, 4, (num_envs,), generator=generator), greedy)
            out = world.step(action)
            next_state = agent.states(out.obs)
            agent.update(state, action, out.reward, next_state, out.terminated, alpha, gamma)
            done = out.terminated | out.truncated
            obs = world.reset(done) if bool(done.any()) else out.obs
            state = agent.states(obs)
            frames += num_envs
            window["reward"] += float(out.reward.sum())
            window["caught"] += int(out.caught.sum())
            window["contacts"] += int(out.contacts.sum())
            window["frames"] += num_envs
            if window["frames"] >= 20_000:
                n = window["frames"]
                history.append(
                    {
                        "frames": frames,
                        "reward_per_step": window["reward"] / n,
                        "epsilon": epsilon,
                        "targets_per_1k": 1000 * window["caught"] / n,
                        "contacts_per_1k": 1000 * window["contacts"] / n,
                    }
                )
                window = {"reward": 0.0, "caught": 0, "contacts": 0, "frames": 0}
            bar.update(num_envs)
    return agent, history

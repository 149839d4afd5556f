"""DQN in CleanRL's single-file shape (its dqn.py), on qnav's batched worlds through `gym.make_vec`, unchanged.

    python examples/cleanrl_dqn.py --num-envs 64 --total-timesteps 500000

The only qnav line is `import qnav` (it registers the id); everything else is the Gymnasium vector API:
same-step autoreset, `final_obs` for the transitions that ended an episode, `RecordEpisodeStatistics`.
"""

from __future__ import annotations

import argparse
import random
import time
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch
from torch import nn

import qnav  # noqa: F401  (registers qnav/Navigation-v0)


@dataclass
class Args:
    env_id: str = "qnav/Navigation-v0"
    scenario: str = "dynamic"
    num_envs: int = 64
    total_timesteps: int = 500_000
    seed: int = 1
    learning_rate: float = 2.5e-4
    buffer_size: int = 100_000
    gamma: float = 0.98
    tau: float = 1.0
    target_network_frequency: int = 500  # in gradient steps
    batch_size: int = 256
    start_e: float = 1.0
    end_e: float = 0.05
    exploration_fraction: float = 0.5
    learning_starts: int = 10_000
    train_frequency: int = 1  # vector steps between gradient steps
    max_episode_steps: int | None = None  # None: the scenario's own episode length


class QNetwork(nn.Module):
    def __init__(self, envs: gym.vector.VectorEnv) -> None:
        super().__init__()
        self.network = nn.Sequential(
            nn.Linear(int(np.prod(envs.single_observation_space.shape)), 256),
            nn.ReLU(),
            nn.Linear(256, 256),
            nn.ReLU(),
            nn.Linear(256, envs.single_action_space.n),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.network(x)


def linear_schedule(start_e: float, end_e: float, duration: int, t: int) -> float:
    """Epsilon falling linearly from start_e to end_e over `duration` env-steps."""
    return max(end_e, start_e + (end_e - start_e) * t / duration)


class ReplayBuffer:
    """A ring of transitions in numpy arrays (CleanRL uses SB3's; this keeps the script to gymnasium and torch)."""

    def __init__(self, size: int, obs_dim: int, rng: np.random.Generator) -> None:
        self.obs = np.zeros((size, obs_dim), np.float32)
        self.next_obs = np.zeros((size, obs_dim), np.float32)
        self.actions = np.zeros(size, np.int64)
        self.rewards = np.zeros(size, np.float32)
        self.dones = np.zeros(size, np.float32)
        self.size, self.pos, self.full, self.rng = size, 0, False, rng

    def add(self, obs, next_obs, actions, rewards, dones) -> None:
        for i in range(len(obs)):
            self.obs[self.pos], self.next_obs[self.pos] = obs[i], next_obs[i]
            self.actions[self.pos], self.rewards[self.pos], self.dones[self.pos] = actions[i], rewards[i], dones[i]
            self.pos = (self.pos + 1) % self.size
            self.full = self.full or self.pos == 0

    def sample(self, batch_size: int) -> tuple[torch.Tensor, ...]:
        index = self.rng.integers(0, self.size if self.full else self.pos, batch_size)
        return tuple(
            torch.as_tensor(a[index]) for a in (self.obs, self.actions, self.next_obs, self.rewards, self.dones)
        )


def main(args: Args) -> dict[str, float]:
    """Train; returns the mean episodic return of the last 20 episodes, the last TD loss and env-steps/s."""
    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    limit = {} if args.max_episode_steps is None else {"max_episode_steps": args.max_episode_steps}
    envs = gym.make_vec(args.env_id, num_envs=args.num_envs, scenario=args.scenario, **limit)
    envs = gym.wrappers.vector.RecordEpisodeStatistics(envs)
    assert isinstance(envs.single_action_space, gym.spaces.Discrete), "only discrete action space is supported"

    q_network = QNetwork(envs)
    optimizer = torch.optim.Adam(q_network.parameters(), lr=args.learning_rate)
    target_network = QNetwork(envs)
    target_network.load_state_dict(q_network.state_dict())
    rb = ReplayBuffer(args.buffer_size, envs.single_observation_space.shape[0], np.random.default_rng(args.seed))

    start_time, returns, loss = time.time(), [], float("nan")
    obs, _ = envs.reset(seed=args.seed)
    iterations = args.total_timesteps // args.num_envs
    for iteration in range(iterations):
        global_step = iteration * args.num_envs
        epsilon = linear_schedule(
            args.start_e, args.end_e, int(args.exploration_fraction * args.total_timesteps), global_step
        )
        if random.random() < epsilon:
            actions = envs.action_space.sample()
        else:
            with torch.no_grad():
                actions = q_network(torch.as_tensor(obs)).argmax(dim=1).numpy()
        next_obs, rewards, terminations, _truncations, infos = envs.step(actions)

        if "episode" in infos:
            returns += infos["episode"]["r"][infos["_episode"]].tolist()
        real_next_obs = next_obs.copy()  # same-step autoreset: an ended episode's last observation is final_obs
        if "_final_obs" in infos:
            ended = infos["_final_obs"]
            real_next_obs[ended] = infos["final_obs"][ended]
        rb.add(obs, real_next_obs, actions, rewards, terminations)
        obs = next_obs

        if global_step > args.learning_starts and iteration % args.train_frequency == 0:
            b_obs, b_actions, b_next_obs, b_rewards, b_dones = rb.sample(args.batch_size)
            with torch.no_grad():
                target_max, _ = target_network(b_next_obs).max(dim=1)
                td_target = b_rewards + args.gamma * target_max * (1 - b_dones)
            old_val = q_network(b_obs).gather(1, b_actions[:, None]).squeeze(1)
            td_loss = nn.functional.mse_loss(td_target, old_val)
            optimizer.zero_grad()
            td_loss.backward()
            optimizer.step()
            loss = td_loss.item()
            if iteration % args.target_network_frequency == 0:
                for target_param, param in zip(target_network.parameters(), q_network.parameters(), strict=True):
                    target_param.data.copy_(args.tau * param.data + (1.0 - args.tau) * target_param.data)
        if iteration % 100 == 0 and returns:
            sps = int(global_step / (time.time() - start_time))
            print(
                f"global_step={global_step}, episodic_return={np.mean(returns[-20:]):.3f}, loss={loss:.4f}, SPS={sps}"
            )
    envs.close()
    steps = iterations * args.num_envs
    return {
        "episodes": len(returns),
        "return": float(np.mean(returns[-20:])),
        "loss": loss,
        "sps": steps / (time.time() - start_time),
    }


def parse(argv: list[str] | None = None) -> Args:
    """Args from `--field-name value` flags, as CleanRL's tyro gives them."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for name, value in vars(Args()).items():
        kind = type(value) if value is not None else int
        parser.add_argument(f"--{name.replace('_', '-')}", type=kind, default=value)
    return Args(**vars(parser.parse_args(argv)))


if __name__ == "__main__":
    torch.set_num_threads(1)
    print(main(parse()))

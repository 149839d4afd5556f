"""n-step returns: `n_step_transitions` against a brute-force pass and TorchRL's `MultiStep`, and on the
collector's batches of the real env."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.data.postprocs import MultiStep

from qnav.agents.config import CollectorConfig, DQNConfig, EpsilonConfig, NetworkConfig
from qnav.agents.dqn import (
    make_actor,
    make_collector,
    make_env,
    make_exploration,
    make_loss,
    make_replay,
    make_transitions,
    n_step_transitions,
)
from qnav.sim import make_scenario


def brute_force(reward, terminated, truncated, gamma, n):
    """Per world and tick: (discounted sum, steps, index of the next observation used, window's last flags)."""
    worlds, ticks = reward.shape
    out = []
    for b in range(worlds):
        for t in range(ticks):
            total, k = 0.0, 0
            while k < n and t + k < ticks:
                total += gamma**k * reward[b, t + k].item()
                k += 1
                if terminated[b, t + k - 1] or truncated[b, t + k - 1]:
                    break
            last = t + k - 1
            out.append((total, k, last, bool(terminated[b, last]), bool(truncated[b, last])))
    return out


@pytest.mark.parametrize("n", [2, 3, 5])
def test_n_step_returns_match_a_brute_force_pass(n):
    g = torch.Generator().manual_seed(n)
    worlds, ticks, gamma = 3, 17, 0.9
    reward = torch.randn(worlds, ticks, generator=g)
    terminated = torch.rand(worlds, ticks, generator=g) < 0.15
    truncated = (torch.rand(worlds, ticks, generator=g) < 0.1) & ~terminated
    obs = torch.randn(worlds, ticks + 1, 2, generator=g)
    batch = TensorDict(
        {
            "observation": obs[:, :-1],
            "action": torch.randint(0, 4, (worlds, ticks), generator=g),
            "next": {
                "observation": obs[:, 1:],
                "reward": reward[..., None],
                "done": (terminated | truncated)[..., None],
                "terminated": terminated[..., None],
                "truncated": truncated[..., None],
            },
        },
        [worlds, ticks],
    )
    out = n_step_transitions(batch.clone(), gamma, n)
    assert out.shape == (worlds * ticks,)
    expected = iter(brute_force(reward, terminated, truncated, gamma, n))
    for b in range(worlds):
        for t in range(ticks):
            total, k, last, term, trunc = next(expected)
            i = b * ticks + t
            assert out["next", "reward"][i].item() == pytest.approx(total, abs=1e-5)
            assert out["steps_to_next_obs"][i].item() == k
            assert torch.equal(out["next", "observation"][i], obs[b, last + 1])
            assert out["next", "terminated"][i].item() == term  # a window ending in a termination bootstraps 0
            assert out["next", "done"][i].item() == (term or trunc)
            assert torch.equal(out["observation"][i], obs[b, t]) and out["action"][i] == batch["action"][b, t]


def test_collector_batches_get_n_step_returns_and_train():
    """The collector's batches are (worlds, time), time last, as `n_step_transitions` assumes; TorchRL's
    `MultiStep` gives them the same rewards, next observations and lengths; the loss takes them."""
    scenario = make_scenario("dynamic", max_steps=6)  # several truncations inside a 16-tick batch
    env = make_env(scenario, 4, seed=0)
    actor = make_actor(env, NetworkConfig(hidden=[16]))
    policy, _ = make_exploration(actor, env, EpsilonConfig())
    algo = DQNConfig(n_step=3, batch_size=32, gamma=0.9)
    in_turn = CollectorConfig(num_envs=4, frames_per_batch=64, workers=0)  # stepping `env` in this process
    raw = next(iter(make_collector(env, policy, in_turn, 64)))
    assert raw.shape == (4, 16)
    continuing = ~raw["next", "done"][:, :-1, 0]  # within a world, the next tick starts where this one ended
    assert torch.equal(raw["next", "observation"][:, :-1][continuing], raw["observation"][:, 1:][continuing])

    replay, transitions = make_replay(algo), make_transitions(algo)
    before = raw.clone()
    stored = transitions(raw)
    steps = stored["steps_to_next_obs"]
    assert stored.shape == (64,) and steps.min() >= 1 and steps.max() == 3 and (steps < 3).any()  # cut by ends
    assert (raw == before).all() and set(raw.keys(True)) == set(before.keys(True))  # logged per tick as collected
    torchrl = MultiStep(algo.gamma, algo.n_step)(raw.clone()).reshape(-1)  # which keeps the first step's flags
    assert torch.equal(stored["steps_to_next_obs"], torchrl["steps_to_next_obs"])
    assert torch.equal(stored["next", "observation"], torchrl["next", "observation"])
    assert torch.allclose(stored["next", "reward"], torchrl["next", "reward"], rtol=1e-6, atol=1e-7)
    collector = make_collector(env, policy, in_turn, 128)
    for batch in collector:
        replay.extend(transitions(batch))
    collector.shutdown()
    loss, _ = make_loss(actor, algo)
    value = loss(replay.sample())["loss"]
    assert torch.isfinite(value) and value.requires_grad

"""Reference rollouts recorded before the sensing options existed (tests/data/reference_rollouts.npz).

`rollout` steps a batch of worlds with a fixed action sequence and per-world auto-reset and returns every
observation, reward and robot position. `python tests/sim_reference.py` records them again (only do that for a
deliberate change of the simulator's results, and say so in the commit).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from qnav.sim import World, make_scenario

PATH = Path(__file__).parent / "data" / "reference_rollouts.npz"
# (scenario, overrides, worlds, ticks, compiled): episodes of 25 ticks, so resets happen inside the rollout
CASES = {
    "dynamic_eager": ("dynamic", {"max_steps": 25}, 6, 60, False),
    "waterworld_eager": ("waterworld", {}, 4, 60, False),
    "dynamic_compiled": ("dynamic", {"max_steps": 25}, 6, 60, True),
}


def rollout(name: str, overrides: dict, worlds: int, ticks: int, compiled: bool, **fields) -> dict[str, np.ndarray]:
    """Observations (ticks + 1, B, obs_dim), rewards and robot positions of a seeded rollout; `fields` are
    extra scenario overrides (the sensing options at their defaults must not change a bit)."""
    world = World(make_scenario(name, **overrides, **fields), worlds, seed=7, compile=compiled)
    actions = torch.randint(0, 4, (ticks, worlds), generator=torch.Generator().manual_seed(3))
    obs, reward, pos = [world.obs.clone()], [], []
    for action in actions:
        out = world.step(action)
        reward.append(out.reward.clone())
        pos.append(world.robot_pos.clone())
        world.reset(out.terminated | out.truncated)
        obs.append(world.obs.clone())
    return {"obs": torch.stack(obs).numpy(), "reward": torch.stack(reward).numpy(), "pos": torch.stack(pos).numpy()}


if __name__ == "__main__":
    arrays = {f"{case}/{key}": value for case, args in CASES.items() for key, value in rollout(*args).items()}
    np.savez_compressed(PATH, **arrays)
    print(f"wrote {PATH} ({PATH.stat().st_size} bytes)")

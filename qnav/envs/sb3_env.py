"""Stable-Baselines3: a `VecEnv` over the batched simulator, so SB3's algorithms step B worlds as one batch
(`pip install qnav[sb3]`).

    from stable_baselines3 import PPO
    from qnav.envs.sb3_env import make_vec_env
    PPO("MlpPolicy", make_vec_env("qnav/Navigation-v0", n_envs=64)).learn(200_000)

SB3's own `make_vec_env(id, n_envs=64)` would step 64 single-world copies one after another (`DummyVecEnv`).

Finished worlds reset in the same step, as SB3 expects: `infos[i]["terminal_observation"]` holds the last
observation and `infos[i]["TimeLimit.truncated"]` says whether the episode was cut by `max_steps`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

from qnav import GYM_ID
from qnav.envs.gym_env import NavigationVectorEnv
from qnav.sim import ScenarioConfig


def make_vec_env(
    env_id: str = GYM_ID, n_envs: int = 1, seed: int | None = None, env_kwargs: dict[str, Any] | None = None
) -> VecEnv:
    """SB3's `make_vec_env` for qnav's id: the n_envs worlds as one batch, with `VecMonitor` recording episodes
    as SB3's per-env `Monitor` would; `env_kwargs` are `gym.make`'s (`scenario=`, `compile_sim=`, fields)."""
    if env_id != GYM_ID:
        raise ValueError(f"env_id: qnav's batched VecEnv is {GYM_ID!r}, got {env_id!r} (use SB3's make_vec_env)")
    env = NavigationSB3VecEnv(n_envs, **(env_kwargs or {}))
    if seed is not None:
        env.seed(seed)
    return VecMonitor(env)


class NavigationSB3VecEnv(VecEnv):
    """`num_envs` worlds of one scenario as an SB3 `VecEnv`, stepped as one batch (`NavigationVectorEnv`)."""

    def __init__(
        self,
        num_envs: int,
        scenario: str | ScenarioConfig = "dynamic",
        device: str = "cpu",
        compile_sim: bool = False,
        **overrides: Any,
    ) -> None:
        self.envs = NavigationVectorEnv(num_envs, scenario, device, compile_sim, **overrides)
        super().__init__(num_envs, self.envs.single_observation_space, self.envs.single_action_space)
        self._actions: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        seed = self._seeds[0]  # one generator seeds the whole batch (`seed(s)` gives worlds s, s + 1, ...)
        obs, _ = self.envs.reset(seed=seed)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions).reshape(self.num_envs)

    def step_wait(self):
        obs, reward, terminated, truncated, info = self.envs.step(self._actions)
        done = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(done):
            infos[i] = {"terminal_observation": info["final_obs"][i], "TimeLimit.truncated": bool(truncated[i])}
        return obs, reward.astype(np.float32), done, infos

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self.envs, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self.envs, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        result = getattr(self.envs, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self):
        return [self.envs.render()]

"""The batched world as one TorchRL environment: B sub-environments stepped together, reset independently."""

from __future__ import annotations

import logging
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from qnav.sim import ScenarioConfig, World, make_scenario

log = logging.getLogger("qnav")


class NavigationEnv(EnvBase):
    """TorchRL `EnvBase` over a `qnav.sim.World` of `num_envs` worlds (batch size [B]).

    Keys: `observation` (B, 152), `action` (B,) in {0..3}, `reward`, `done`, `terminated`, `truncated` (B, 1),
    and the ground truth `caught`, `contacts`, `clearance`, `wall_contact` (B, 1). Partial resets follow
    TorchRL's `_reset` mask, so collectors auto-reset each finished sub-environment. `compile_sim=True`
    compiles the simulator's tick (TorchRL reserves the name `compile` for compiling the whole env).
    """

    batch_locked = True

    def __init__(
        self,
        scenario: ScenarioConfig,
        num_envs: int = 1,
        device: str | torch.device = "cpu",
        seed: int | None = None,
        compile_sim: bool = False,
    ) -> None:
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        if compile_sim:  # silent otherwise for a minute or more
            log.info(
                "the first steps of %d %s worlds compile the simulator's tick (torch.compile: about a minute with a "
                "cold inductor cache, seconds with a warm one)",
                num_envs,
                scenario.name,
            )
        self.world = World(scenario, num_envs, device=self.device, seed=seed, compile=compile_sim)
        self.scenario = scenario
        B, D = num_envs, self.world.obs_dim
        self.observation_spec = Composite(
            observation=Unbounded((B, D), dtype=torch.float32, device=self.device),
            caught=Unbounded((B, 1), dtype=torch.int32, device=self.device),
            contacts=Unbounded((B, 1), dtype=torch.int32, device=self.device),
            clearance=Unbounded((B, 1), dtype=torch.float32, device=self.device),
            wall_contact=Categorical(2, (B, 1), dtype=torch.bool, device=self.device),
            shape=(B,),
        )
        self.action_spec = Categorical(4, (B,), dtype=torch.int64, device=self.device)
        self.reward_spec = Unbounded((B, 1), dtype=torch.float32, device=self.device)
        flag = Categorical(2, (B, 1), dtype=torch.bool, device=self.device)
        self.done_spec = Composite(done=flag, terminated=flag.clone(), truncated=flag.clone(), shape=(B,))

    def _reset(self, tensordict: TensorDictBase | None, **kwargs: Any) -> TensorDictBase:
        mask = None
        if tensordict is not None and "_reset" in tensordict:
            mask = tensordict.get("_reset").reshape(-1)
        obs = self.world.reset(mask)
        B = self.batch_size[0]
        false = torch.zeros(B, 1, dtype=torch.bool, device=self.device)
        zeros = torch.zeros(B, 1, dtype=torch.int32, device=self.device)
        return TensorDict(
            {
                "observation": obs,  # a fresh tensor per reset and step (see `World.reset`)
                "caught": zeros,
                "contacts": zeros.clone(),
                "clearance": self.world.clearance()[:, None],
                "wall_contact": false.clone(),
                "done": false,
                "terminated": false.clone(),
                "truncated": false.clone(),
            },
            batch_size=self.batch_size,
            device=self.device,
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        out = self.world.step(tensordict.get("action"))
        terminated, truncated = out.terminated[:, None], out.truncated[:, None]
        return TensorDict(
            {
                "observation": out.obs,
                "reward": out.reward[:, None],
                "done": terminated | truncated,
                "terminated": terminated,
                "truncated": truncated,
                "caught": out.caught[:, None],
                "contacts": out.contacts[:, None],
                "clearance": out.clearance[:, None],
                "wall_contact": out.wall_contact[:, None],
            },
            batch_size=self.batch_size,
            device=self.device,
        )

    def _set_seed(self, seed: int | None) -> None:
        self.world.generator.manual_seed(seed if seed is not None else torch.seed())


def make_env(
    scenario: str | ScenarioConfig = "dynamic",
    num_envs: int = 1,
    device: str | torch.device = "cpu",
    seed: int | None = None,
    compile_sim: bool = False,
    **overrides: Any,
) -> NavigationEnv:
    """A batched TorchRL env of a preset (or config) with field overrides, e.g. `n_obstacles=40`.

    `compile_sim` compiles the simulator's tick (`World(compile=True)`); TorchRL's own `compile=` kwarg
    would instead trace the whole env step, respawn loop included, and is not what you want here.
    """
    scenario = make_scenario(scenario, **overrides)
    return NavigationEnv(scenario, num_envs, device=device, seed=seed, compile_sim=compile_sim)

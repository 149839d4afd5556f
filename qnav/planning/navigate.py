"""The paper's Fig. 1 scheme: a global path combined with the action chosen locally.

A `Navigator` is both the guide factory a rollout (or env) calls per batch of worlds and the policy. Modes:
- `waypoint`: the next waypoint is shown to the local policy as the target to reach (a brain trained in the goal
  task with waypoints, or any laser policy such as the potential field, which then follows the path);
- `arbitration`: argmax_a Q(s, a) + weight * (e_a . path direction), e_a the action's push, with a brain
  trained in the chase task (no waypoint shown);
- `follow`: path following alone, no learned part: the action whose velocity after damping is nearest the
  terminal speed along the path direction;
- `dwa`: A* + a dynamic-window local planner on the laser alone (`qnav.planning.dwa`), the classic anchor;
- `shield`: as `waypoint`, with the local policy's action kept only where the dynamic window, a tick after it,
  still has an admissible way out from what the laser sees, and the dynamic window's own choice otherwise (a
  safety shield around the learned action);
- `oracle`: model-predictive control on the simulator's true state (`qnav.planning.oracle`): privileged, an
  upper bound, not a robot method.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum

import torch
from torch import Tensor

from qnav.planning.dwa import DWAConfig, DynamicWindow, track
from qnav.planning.guide import Guide
from qnav.planning.oracle import Oracle, OracleConfig

ACTIONS = torch.tensor([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])  # world.md: left, right, up, down


class Mode(StrEnum):
    none = "none"  # the local policy alone, no path
    waypoint = "waypoint"
    arbitration = "arbitration"
    follow = "follow"
    dwa = "dwa"  # A* + dynamic window, laser only
    shield = "shield"  # waypoint, the local policy's unsafe actions replaced by the dynamic window's
    oracle = "oracle"  # privileged: plans on the simulator's state


PLANNERS = (Mode.follow, Mode.dwa, Mode.oracle)  # the modes that choose the action themselves, with no policy


@dataclass
class PlannerConfig:
    """How `qnav train` / `qnav evaluate` combine the global path with the local action (`planner.*`)."""

    mode: Mode = Mode.none  # none, waypoint (a), arbitration (b), follow (c: the path alone), dwa, shield, oracle
    weight: float = 0.05  # arbitration: weight of the path alignment against Q (about a chase brain's action gap)
    resolution: float = 10.0  # grid cell size (world units)
    lookahead: float = 40.0  # how far ahead on the path the waypoint is
    map_obstacles: bool = False  # mark each obstacle the laser senses on the map and plan round it (still ones)
    # the path keeps this much beyond touching from a mapped obstacle; 4, 8 and 12 were within 0.003 of each other
    # (brain + shield, static, seeds 100-101): 8, the shield's margin
    map_margin: float = 8.0
    dwa: DWAConfig = field(default_factory=DWAConfig)  # mode dwa: the local planner's prediction and score
    oracle: OracleConfig = field(default_factory=OracleConfig)  # mode oracle: the privileged planner's search

    def __post_init__(self) -> None:
        from qnav.sim import ConfigError

        self.mode = Mode(self.mode)
        if self.weight < 0:
            raise ConfigError(f"planner.weight: must be >= 0, got {self.weight}")
        if self.resolution <= 0:
            raise ConfigError(f"planner.resolution: must be > 0, got {self.resolution}")
        if self.map_margin < 0:
            raise ConfigError(f"planner.map_margin: must be >= 0, got {self.map_margin}")
        if self.lookahead < self.resolution:
            raise ConfigError(f"planner.lookahead: must be >= planner.resolution, got {self.lookahead}")


class Navigator:
    def __init__(
        self,
        mode: Mode | str,
        policy: Callable[[Tensor], Tensor] | None = None,
        q_values: Callable[[Tensor], Tensor] | None = None,
        weight: float = 0.05,
        resolution: float = 10.0,
        lookahead: float = 40.0,
        map_obstacles: bool = False,
        map_margin: float = 8.0,
        dwa: DWAConfig | None = None,
        oracle: OracleConfig | None = None,
    ) -> None:
        self.mode = Mode(mode)
        if self.mode is Mode.none:
            raise ValueError("a navigator needs a mode: waypoint, arbitration, follow, dwa, shield or oracle")
        if self.mode in (Mode.waypoint, Mode.shield) and policy is None:
            raise ValueError(f"mode {self.mode} needs the local policy that chases the waypoint")
        if self.mode is Mode.arbitration and q_values is None:
            raise ValueError("mode arbitration needs a brain's Q-values")
        self.policy, self.q_values, self.weight = policy, q_values, weight
        self.resolution, self.lookahead = resolution, lookahead
        self.map_obstacles, self.map_margin = map_obstacles, map_margin
        self.dwa, self.oracle = dwa, oracle
        self.guide: Guide | None = None
        self.planner: DynamicWindow | Oracle | None = None
        self.kept, self.acted = torch.zeros((), dtype=torch.long), 0  # mode shield: the policy's actions kept

    @classmethod
    def from_config(cls, cfg: PlannerConfig, policy=None, q_values=None) -> Navigator:
        return cls(
            cfg.mode,
            policy,
            q_values,
            cfg.weight,
            cfg.resolution,
            cfg.lookahead,
            cfg.map_obstacles,
            cfg.map_margin,
            cfg.dwa,
            cfg.oracle,
        )

    def __call__(self, world) -> Guide:
        """The guide for a new batch of worlds (what `rollout(guide=...)` and the env call)."""
        beacon = self.mode in (Mode.waypoint, Mode.shield)
        self.guide = Guide(world, self.resolution, self.lookahead, beacon, self.map_obstacles, self.map_margin)
        self.accel, self.damping, self.terminal = world.config.accel, world.config.damping, world.config.terminal_speed
        if self.mode in (Mode.dwa, Mode.shield):
            self.planner = DynamicWindow(world.config, world.laser, self.guide, self.dwa, world.compiled)
        elif self.mode is Mode.oracle:
            self.planner = Oracle(world, self.guide, self.oracle)
        return self.guide

    def act(self, observation: Tensor) -> Tensor:
        if self.guide is None:
            raise RuntimeError("the navigator has no worlds yet: pass it as the rollout's guide")
        if self.mode is Mode.waypoint:
            return self.policy(observation)
        if self.mode is Mode.shield:
            action, kept = self.planner.shield(observation, self.policy(observation))
            self.kept, self.acted = self.kept + kept.sum(), self.acted + kept.numel()  # no sync per tick
            return action
        if self.planner is not None:
            return self.planner(observation)
        pushes = ACTIONS.to(observation.device)
        if self.mode is Mode.arbitration:
            alignment = self.guide.direction @ pushes.T  # (B, 4)
            return (self.q_values(observation) + self.weight * alignment).argmax(-1)
        return track(self.guide.velocity, self.terminal * self.guide.direction, self.accel * pushes, self.damping)

    @property
    def override_rate(self) -> float:
        """Mode shield: the fraction of the actions so far that the dynamic window chose instead of the policy."""
        return 1.0 - int(self.kept) / max(self.acted, 1)


def with_navigator(
    cfg: PlannerConfig,
    policy: Callable[[Tensor], Tensor] | None,
    q_values: Callable[[Tensor], Tensor] | None = None,
) -> tuple[Callable[[Tensor], Tensor] | None, Navigator | None]:
    """(policy, navigator or None): the local policy combined with the global path as `cfg.mode` says; the
    navigator is the rollout's `guide`. `q_values`: a brain's network, for mode arbitration."""
    if cfg.mode is Mode.none:
        return policy, None
    navigator = Navigator.from_config(cfg, policy, q_values)
    return navigator.act, navigator

"""The batched tensor world of world.md: layouts, physics, laser, scenarios. Imports torch only."""

from qnav.sim.config import (
    PRESETS,
    ConfigError,
    RewardConfig,
    ScenarioConfig,
    SensorConfig,
    make_scenario,
)
from qnav.sim.world import ACTION_NAMES, VALUES_PER_RAY, StepOutput, World

__all__ = [
    "ACTION_NAMES",
    "PRESETS",
    "VALUES_PER_RAY",
    "ConfigError",
    "RewardConfig",
    "ScenarioConfig",
    "SensorConfig",
    "StepOutput",
    "World",
    "make_scenario",
]

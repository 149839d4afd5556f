"""The batched tensor world of docs/world.md: layouts, physics, laser, spawning, scenarios. Imports torch only."""

from qnav.sim.config import (
    PRESETS,
    ConfigError,
    RewardConfig,
    ScenarioConfig,
    SensorConfig,
    make_scenario,
)
from qnav.sim.physics import ACTION_NAMES
from qnav.sim.sensing import VALUES_PER_RAY
from qnav.sim.world import StepOutput, World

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

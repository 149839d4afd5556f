"""Structured configs: the dataclasses Hydra validates every composed config against.

The scenario and reward schemas are `qnav.sim`'s own dataclasses, so a typo in a field name, a wrong type or
an unknown enum value fails at composition, and `OmegaConf.to_object` runs their value checks before any work.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

from qnav.sim.config import RewardConfig, ScenarioConfig

CONF_DIR = str(Path(__file__).resolve().parents[2] / "conf")


@dataclass
class DemoConfig:
    scenario: ScenarioConfig = MISSING
    num_worlds: int = 4  # worlds stepped together; the picture shows the first
    steps: int = 300
    seed: int = 0
    gif_every: int = 3  # keep every n-th frame in the GIF
    device: str = "cpu"


@dataclass
class BenchConfig:
    scenarios: list[str] = field(default_factory=lambda: ["stationary", "dynamic", "waterworld"])
    batch_sizes: list[int] = field(default_factory=lambda: [1, 64, 1024, 8192])
    env_steps: int = 100_000  # per measurement: steps = max(min_steps, env_steps // B)
    min_steps: int = 20
    max_steps: int = 2000
    repeats: int = 3  # the median is reported
    threads: int = 1
    compile: bool = True
    device: str = "cpu"
    torchrl: bool = True  # also measure the TorchRL env
    output: str = "BENCHMARKS.sim.md"  # the table, written into the run dir


def register() -> None:
    cs = ConfigStore.instance()
    cs.store(group="scenario", name="schema", node=ScenarioConfig)
    cs.store(group="reward", name="schema", node=RewardConfig, package="scenario.reward")
    cs.store(name="demo_schema", node=DemoConfig)
    cs.store(name="bench_schema", node=BenchConfig)

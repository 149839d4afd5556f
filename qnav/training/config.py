"""The settings of a training run (`qnav train`, each trial of `qnav tune`): the groups of conf/train.yaml."""

from __future__ import annotations

from dataclasses import dataclass, field

from qnav.agents.config import (
    CollectorConfig,
    DQNConfig,
    EpsilonConfig,
    NetworkConfig,
    ShapingConfig,
    check_positive,
)
from qnav.eval import protocol
from qnav.planning import Mode, PlannerConfig
from qnav.sim import PRESETS, ConfigError, ScenarioConfig
from qnav.tracking.config import TrackingConfig


@dataclass
class TrainEvalConfig:
    """The evaluation that ends a training run: the greedy brain on each listed scenario (a child run each,
    with every figure of metrics.md, Fig. 5, trajectory and GIF), and a uniformly random policy on the training
    scenario for comparison."""

    scenarios: list[str] = field(
        default_factory=list
    )  # presets; the training scenario's name means it, overrides included
    num_envs: int = protocol.NUM_ENVS
    steps: int = protocol.STEPS
    # development seeds, offset by EVAL_SEED_OFFSET: disjoint from training's
    seeds: list[int] = field(default_factory=lambda: list(protocol.TRAINING_EVAL_SEEDS))
    burn_in: int | None = None  # continuing scenarios: unrecorded ticks first; null: 10,000 (metrics.md)
    min_ticks: int = protocol.MIN_TICKS  # continuing scenarios: the fewest robot-ticks measured, all seeds together
    interim_every: int = 0  # frames between short greedy evaluations while training (metrics interim.*); 0: none
    interim_envs: int = 16
    interim_steps: int = 500  # on the first eval seed

    def __post_init__(self) -> None:
        if self.interim_every < 0:
            raise ConfigError(f"eval.interim_every: must be >= 0, got {self.interim_every}")
        check_positive(self, "eval.", "num_envs", "steps", "interim_envs", "interim_steps", "min_ticks")
        if not self.seeds:
            raise ConfigError("eval.seeds: the final evaluation needs at least one seed")
        if self.burn_in is not None and self.burn_in < 0:
            raise ConfigError(f"eval.burn_in: must be >= 0 or null, got {self.burn_in}")


@dataclass
class TrainConfig:
    """A training run. The four groups without a default are what conf/train.yaml's defaults list chooses (Hydra
    reads a field without a default as one it must be given)."""

    scenario: ScenarioConfig
    network: NetworkConfig
    epsilon: EpsilonConfig
    algo: DQNConfig
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    eval: TrainEvalConfig = field(default_factory=TrainEvalConfig)
    shaping: ShapingConfig = field(default_factory=ShapingConfig)
    seed: int = 0
    threads: int = 1  # torch threads (more stall on a shared 2-core machine)
    resume: str | None = None  # a run dir or MLflow run id to continue
    progress: bool = True
    planner: PlannerConfig = field(default_factory=PlannerConfig)  # mode waypoint: train the goal task on waypoints

    def __post_init__(self) -> None:
        check_positive(self, "", "threads")
        if self.planner.mode not in (Mode.none, Mode.waypoint):
            raise ConfigError(f"planner.mode: training takes none or waypoint, got {self.planner.mode}")
        if self.planner.mode is not Mode.none and self.scenario.task != "goal":
            raise ConfigError(f"planner.mode: a planner needs a goal scenario, {self.scenario.name!r} is a chase task")
        for name in self.eval.scenarios:  # found before training, not after it
            if name != self.scenario.name and name not in PRESETS:
                raise ConfigError(f"eval.scenarios: unknown preset {name!r} (choose from {', '.join(PRESETS)})")
        if self.scenario.sensor.goal_inputs:  # the final evaluation gives the other goal presets the same inputs
            for name in self.eval.scenarios:
                if name != self.scenario.name and name in PRESETS and PRESETS[name].task != "goal":
                    raise ConfigError(
                        f"eval.scenarios: {name!r} is a chase task, and a brain trained with "
                        "scenario.sensor.goal_inputs=true reads a goal's bearing"
                    )

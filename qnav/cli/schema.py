"""Structured configs: the dataclasses Hydra validates every composed config against.

The scenario and reward schemas are `qnav.sim`'s own dataclasses, so a typo in a field name, a wrong type or
an unknown enum value fails at composition, and `OmegaConf.to_object` runs their value checks before any work.
"""

from __future__ import annotations

import secrets
from dataclasses import dataclass, field, replace
from enum import StrEnum
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, OmegaConf

from qnav.agents.config import DQNConfig, EpsilonConfig, NetworkConfig
from qnav.baselines import PotentialFieldConfig
from qnav.eval.metrics import POOL_IGNORE
from qnav.planning import Mode, PlannerConfig
from qnav.sim.config import ConfigError, RewardConfig, ScenarioConfig

ROOT = Path(__file__).resolve().parents[2]
if not (ROOT / "conf" / "train.yaml").is_file():  # an installed qnav: the build put conf/ and sweeps/ here
    ROOT = Path(__file__).resolve().parents[1] / "_data"
CONF_DIR = str(ROOT / "conf")
SWEEPS_DIR = ROOT / "sweeps"  # `+sweep=<name>`: sweeps/<name>.yaml; `qnav tune space=<name>`: sweeps/tune/<name>.yaml
REPORT_SEEDS = (0, 1, 2, 3, 4)  # the evaluation seeds `qnav evaluate` and `qnav report` use by default
TUNE_SEEDS = (100, 101, 102)  # the evaluation seeds `qnav tune` scores trials on: never a report's


TRACKING_SCHEMES = ("sqlite", "http", "https", "postgresql", "mysql", "mssql", "databricks", "file")


def check_positive(owner: Any, prefix: str, *names: str) -> None:
    """`ConfigError` naming the first of `owner`'s fields `names` that is not > 0."""
    for name in names:
        if getattr(owner, name) <= 0:
            raise ConfigError(f"{prefix}{name}: must be > 0, got {getattr(owner, name)}")


def check_device(field_name: str, value: str) -> None:
    """A torch device this machine has: `cpu`, or `cuda[:i]` where CUDA is available."""
    import torch

    try:
        device = torch.device(value)
    except (RuntimeError, TypeError):
        raise ConfigError(f"{field_name}: not a device: {value!r} (cpu, cuda or cuda:<index>)") from None
    if device.type not in ("cpu", "cuda"):
        raise ConfigError(f"{field_name}: qnav runs on cpu or cuda, got {value!r}")
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise ConfigError(f"{field_name}: CUDA is not available on this machine")
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise ConfigError(f"{field_name}: no {value} here ({torch.cuda.device_count()} CUDA device(s))")


def check_tracking_uri(field_name: str, uri: str | None) -> None:
    if uri is None:
        return
    scheme = urlparse(uri).scheme.split("+")[0]
    if scheme not in TRACKING_SCHEMES:
        raise ConfigError(
            f"{field_name}: {uri!r} is not an MLflow tracking URI (e.g. sqlite:///outputs/mlflow.db, http://host:5000)"
        )


class Goal(StrEnum):
    maximize = "maximize"
    minimize = "minimize"


@dataclass
class DemoConfig:
    scenario: ScenarioConfig = MISSING
    num_worlds: int = 4  # worlds stepped together; the picture shows the first
    steps: int = 300
    seed: int = 0
    gif_every: int = 3  # keep every n-th frame in the GIF
    device: str = "cpu"
    brain: str | None = None  # null: a random policy; else a brain folder, runs:/<id>/brain or pretrained:<name>

    def __post_init__(self) -> None:
        check_positive(self, "", "num_worlds", "steps", "gif_every")
        check_device("device", self.device)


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
    gym: bool = True  # also the single-robot Gymnasium env (rows with B = 1), and what it costs to start
    output: str = "BENCHMARKS.sim.md"  # the table, written into the run dir

    def __post_init__(self) -> None:
        check_positive(self, "", "env_steps", "min_steps", "max_steps", "repeats", "threads")
        for i, batch in enumerate(self.batch_sizes):
            if batch <= 0:
                raise ConfigError(f"batch_sizes[{i}]: must be > 0, got {batch}")
        check_device("device", self.device)


@dataclass
class CollectorConfig:
    num_envs: int = 128  # worlds stepped together (one TorchRL env of batch [num_envs])
    frames_per_batch: int = 2048  # frames per collector batch (num_envs x steps per world)
    compile_sim: bool = True  # torch.compile the simulator's tick (a minute once, cached after)
    device: str = "cpu"
    workers: int = 1  # n processes collect while this one updates (one core each); 0: collect between updates

    def __post_init__(self) -> None:
        check_positive(self, "collector.", "num_envs", "frames_per_batch")
        if self.workers < 0:
            raise ConfigError(f"collector.workers: must be >= 0, got {self.workers}")
        check_device("collector.device", self.device)


@dataclass
class TrackingConfig:
    tracking_uri: str | None = None  # null: $MLFLOW_TRACKING_URI, else sqlite:///outputs/mlflow.db
    experiment: str | None = None  # null: qnav-<scenario name>
    run_name: str | None = None  # null: <scenario>-<network>-<epsilon>-s<seed>
    log_every: int = 1  # collector batches per logged metric row
    checkpoint_every: int = 500_000  # frames between checkpoints (also one at the end)
    checkpoint_replay: bool = True  # the replay memory in checkpoint.pt (250 MB when full, ~1.6 s); false: refilled
    sweep_metric: str = "reward_per_step"  # a multirun's parent run names the job best at this final metric
    sweep_goal: Goal = Goal.maximize
    register: bool = False  # train: register the brain as MLflow model qnav-<scenario> (models:/qnav-<scenario>/<v>)

    def __post_init__(self) -> None:
        check_positive(self, "tracking.", "log_every", "checkpoint_every")
        check_tracking_uri("tracking.tracking_uri", self.tracking_uri)


@dataclass
class ShapingConfig:
    """Reward shaping for training only: the final evaluation, `qnav evaluate` and every report score the
    scenario's own reward, so a shaped brain is compared with the baselines on equal terms."""

    safety_scale: float = 1.0  # multiplies the scenario's reward.safety_penalty while training (0: none)

    def __post_init__(self) -> None:
        if not self.safety_scale >= 0:
            raise ConfigError(f"shaping.safety_scale: must be >= 0, got {self.safety_scale}")

    def apply(self, scenario: ScenarioConfig) -> ScenarioConfig:
        """`scenario` as trained on."""
        if self.safety_scale == 1.0:
            return scenario
        reward = replace(scenario.reward, safety_penalty=scenario.reward.safety_penalty * self.safety_scale)
        return replace(scenario, reward=reward)


@dataclass
class TrainEvalConfig:
    """The evaluation that ends a training run: the greedy brain on each listed scenario (a child run each,
    with every figure of metrics.md, Fig. 5, trajectory and GIF), and a uniformly random policy on the training
    scenario for comparison."""

    scenarios: list[str] = field(
        default_factory=list
    )  # presets; the training scenario's name means it, overrides included
    num_envs: int = 64
    steps: int = 1000
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])  # offset by EVAL_SEED_OFFSET: disjoint from training
    burn_in: int | None = None  # continuing scenarios: unrecorded ticks first; null: 10,000 (metrics.md)
    min_ticks: int = 500_000  # continuing scenarios: the fewest robot-ticks measured, all seeds together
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
    scenario: ScenarioConfig = MISSING
    network: NetworkConfig = MISSING
    epsilon: EpsilonConfig = MISSING
    algo: DQNConfig = MISSING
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


@dataclass
class EvaluateConfig:
    scenario: ScenarioConfig = MISSING
    policy: str = "brain"  # brain, tabular_q, random, greedy, potential_field (unused with planner.mode=follow)
    brain: str | None = None  # a brain folder or runs:/<run id>/brain (policy=brain); the Q-table folder (tabular_q)
    explore: float = 0.0  # epsilon while evaluating a brain: random actions at this rate (0: greedy)
    num_envs: int = 64  # worlds per seed, stepped together
    steps: int = 1000  # recorded ticks per world and seed (continuing scenarios: raised to reach 500k in all)
    seeds: list[int] = field(default_factory=lambda: list(REPORT_SEEDS))  # independent, disjoint from training
    burn_in: int | None = None  # unrecorded ticks first; null: 10,000 for a continuing scenario, else 0
    min_ticks: int = 500_000  # continuing scenarios: the fewest robot-ticks measured, all seeds together
    record_steps: int = 1000  # ticks of world 0's first episode kept for Fig. 5, the trajectory and the GIF
    gif_every: int = 4  # every n-th recorded tick becomes a GIF frame
    potential_field: PotentialFieldConfig = field(default_factory=PotentialFieldConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    compile_sim: bool = False  # torch.compile the evaluation worlds (worth it for long continuing runs)
    device: str = "cpu"
    threads: int = 1
    planner: PlannerConfig = field(default_factory=PlannerConfig)  # goal scenarios: waypoint, arbitration, follow
    progress: bool = True  # a progress bar over the evaluation's ticks

    def __post_init__(self) -> None:
        check_positive(self, "", "num_envs", "steps", "min_ticks", "record_steps", "gif_every", "threads")
        if not self.seeds:
            raise ConfigError("seeds: an evaluation needs at least one seed")
        if self.burn_in is not None and self.burn_in < 0:
            raise ConfigError(f"burn_in: must be >= 0 or null, got {self.burn_in}")
        if not 0 <= self.explore <= 1:
            raise ConfigError(f"explore: must be in [0, 1], got {self.explore}")
        check_device("device", self.device)
        if self.planner.mode is not Mode.none and self.scenario.task != "goal":
            raise ConfigError(f"planner: path planning needs a goal scenario, {self.scenario.name!r} is a chase task")
        if self.planner.mode is Mode.arbitration and self.policy != "brain":
            raise ConfigError("planner.mode: arbitration weighs a brain's Q-values: it needs policy=brain")


@dataclass
class CompareConfig:
    experiments: list[str] = field(default_factory=list)  # experiment names; empty: every qnav experiment
    filter: str = ""  # an MLflow filter, e.g. "tags.qnav.command = 'evaluate'"
    tags: dict[str, str] = field(default_factory=dict)  # tag equalities, e.g. {qnav.policy: greedy}
    sweep: str | None = None  # a sweep id (tag qnav.sweep_id)
    run_ids: list[str] = field(default_factory=list)
    metrics: list[str] = field(
        default_factory=lambda: ["targets_per_1k", "contacts_per_1k", "reward_per_step", "collision_index_mean"]
    )
    columns: list[str] = field(
        default_factory=lambda: [
            "tags.mlflow.runName",
            "tags.qnav.command",
            "tags.qnav.policy",
            "tags.qnav.scenario",
            "tags.qnav.job_overrides",
        ]
    )
    plot: bool = True  # a bar chart per metric, with 95% intervals when the runs have them
    pool: bool = True  # also a table of recipes: runs that differ only in `pool_ignore` params, pooled
    pool_ignore: list[str] = field(default_factory=lambda: list(POOL_IGNORE))  # params that leave the recipe
    tracking_uri: str | None = None
    output: str = "comparison"  # file stem in the run dir: .csv, .md, .png

    def __post_init__(self) -> None:
        check_tracking_uri("tracking_uri", self.tracking_uri)


@dataclass
class ReportConfig:
    """The paper's two experiments side by side: brains and baselines on each scenario, tables and Fig. 5."""

    scenarios: list[str] = field(default_factory=lambda: ["stationary", "dynamic"])
    overrides: dict[str, Any] = field(default_factory=dict)  # scenario fields on every preset: +overrides.max_steps=9
    brains: dict[str, str] = field(default_factory=dict)  # label -> brain folder or runs:/<id>/brain
    tables: dict[str, str] = field(default_factory=dict)  # label -> tabular_q folder (the paper's Algorithm 1)
    baselines: list[str] = field(default_factory=lambda: ["random", "greedy", "potential_field"])
    num_envs: int = 64
    steps: int = 1000
    seeds: list[int] = field(default_factory=lambda: list(REPORT_SEEDS))
    gif_every: int = 4
    potential_field: PotentialFieldConfig = field(default_factory=PotentialFieldConfig)
    output: str = "docs/results"  # folder for results.md, results.csv and the pictures
    compile_sim: bool = False  # torch.compile the worlds: a minute once, then ~10x faster ticks (long reports)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    threads: int = 1
    progress: bool = True  # a progress bar per policy and scenario

    def __post_init__(self) -> None:
        check_positive(self, "", "num_envs", "steps", "gif_every", "threads")
        if not self.seeds:
            raise ConfigError("seeds: a report needs at least one seed")


@dataclass
class ParamRange:
    """One dimension of a search space: `float` / `int` (low, high, log, step) or `categorical` (choices)."""

    type: str = "float"
    low: float | None = None
    high: float | None = None
    log: bool = False
    step: float | None = None
    choices: list[Any] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.type not in ("float", "int", "categorical"):
            raise ConfigError(f"type: must be float, int or categorical, got {self.type!r}")
        if self.type == "categorical":
            if not self.choices:
                raise ConfigError("choices: a categorical parameter needs at least one choice")
        elif self.low is None or self.high is None or not self.low < self.high:
            raise ConfigError(f"low, high: need low < high, got {self.low}, {self.high}")
        elif self.log and self.low <= 0:
            raise ConfigError(f"low: a log range needs low > 0, got {self.low}")


@dataclass
class Objective:
    """The value a study optimises, from an evaluation's figures: `metric - sum(weight * penalty metric)`."""

    metric: str = "targets_per_1k"
    penalties: dict[str, float] = field(default_factory=dict)  # e.g. {contacts_per_1k: 2.0}

    def value(self, figures: dict[str, float]) -> float:
        missing = [m for m in (self.metric, *self.penalties) if m not in figures]
        if missing:
            raise ConfigError(f"objective: no figure named {missing} (have {sorted(figures)})")
        return figures[self.metric] - sum(w * figures[m] for m, w in self.penalties.items())


@dataclass
class SearchSpace:
    """A study: `sweeps/tune/<name>.yaml`."""

    study: str = MISSING  # the Optuna study (and MLflow parent run) name; reruns resume it
    direction: Goal = Goal.maximize
    objective: Objective = field(default_factory=Objective)
    overrides: list[str] = field(default_factory=list)  # `qnav train` overrides every trial shares
    params: dict[str, ParamRange] = field(default_factory=dict)  # override key -> its range


@dataclass
class PrunerConfig:
    kind: str = "median"  # median (Optuna's MedianPruner) or none
    n_startup_trials: int = 3  # trials that are never pruned
    n_warmup_steps: int = 0  # interim evaluations of a trial before it may be pruned


@dataclass
class TuneConfig:
    space: SearchSpace = MISSING
    n_trials: int = 20  # finished trials (complete or pruned) the study should hold; a rerun adds what is missing
    train: list[str] = field(default_factory=list)  # more `qnav train` overrides for every trial
    interim_every: int = 250_000  # frames between the interim evaluations the pruner judges
    pruner: PrunerConfig = field(default_factory=PrunerConfig)
    storage: str | None = None  # null: sqlite:///outputs/optuna.db
    seed: int = 0  # the sampler's
    eval_seeds: list[int] = field(default_factory=lambda: list(TUNE_SEEDS))  # trials are scored on these
    tracking: TrackingConfig = field(default_factory=TrackingConfig)

    def __post_init__(self) -> None:
        check_positive(self, "", "n_trials")
        if self.interim_every < 0:
            raise ConfigError(f"interim_every: must be >= 0, got {self.interim_every}")
        if not self.eval_seeds:
            raise ConfigError("eval_seeds: a trial needs at least one evaluation seed")
        shared = sorted(set(self.eval_seeds) & set(REPORT_SEEDS))
        if shared:  # metrics.md: a tuner's seeds are disjoint from the ones reports use
            raise ConfigError(f"eval_seeds: {shared} are evaluation seeds of the reports (0-4): choose others")
        if self.pruner.kind not in ("median", "none"):
            raise ConfigError(f"pruner.kind: must be median or none, got {self.pruner.kind!r}")


@dataclass
class UIConfig:
    experiment: str | None = None  # its runs table is the URL printed; null: the qnav experiment updated last
    host: str = "127.0.0.1"
    port: int = 5000
    tracking_uri: str | None = None  # null: $MLFLOW_TRACKING_URI, else sqlite:///outputs/mlflow.db
    startup_timeout: float = 60.0  # seconds to wait for the server to answer

    def __post_init__(self) -> None:
        check_tracking_uri("tracking_uri", self.tracking_uri)
        check_positive(self, "", "port", "startup_timeout")


SWEEP_COMMANDS = ("train", "evaluate")  # the commands that take `-m +sweep=<name>`


def register(command: str = "train") -> None:
    """Put the schemas (and, for the sweepable commands, the sweeps) into Hydra's ConfigStore."""
    # run dirs end in a token of their own: two commands started in the same second never share one
    OmegaConf.register_new_resolver("qnav_run_id", lambda: secrets.token_hex(2), use_cache=True, replace=True)
    cs = ConfigStore.instance()
    cs.store(group="scenario", name="schema", node=ScenarioConfig)
    cs.store(group="reward", name="schema", node=RewardConfig, package="scenario.reward")
    cs.store(name="demo_schema", node=DemoConfig)
    cs.store(name="bench_schema", node=BenchConfig)
    cs.store(name="train_schema", node=TrainConfig)
    cs.store(name="evaluate_schema", node=EvaluateConfig)
    cs.store(name="compare_schema", node=CompareConfig)
    cs.store(name="report_schema", node=ReportConfig)
    cs.store(name="tune_schema", node=TuneConfig)
    cs.store(name="ui_schema", node=UIConfig)
    for group, node in [
        ("network", NetworkConfig),
        ("epsilon", EpsilonConfig),
        ("algo", DQNConfig),
        ("collector", CollectorConfig),
        ("tracking", TrackingConfig),
    ]:
        cs.store(group=group, name="schema", node=node)
    if command in SWEEP_COMMANDS:  # sweeps live outside conf/ (the design card's sweeps/)
        for path in sorted(SWEEPS_DIR.glob("*.yaml")):
            cs.store(group="sweep", name=path.stem, node=OmegaConf.load(path), package=package_of(path))
    else:  # elsewhere `sweep` is a plain field (`qnav compare sweep=<id>`), not this group
        cs.repo.pop("sweep", None)
    for path in sorted((SWEEPS_DIR / "tune").glob("*.yaml")):
        cs.store(group="space", name=path.stem, node=OmegaConf.load(path))


def package_of(path: Path) -> str | None:
    """The `# @package <name>` header of a config file (ConfigStore entries do not read it themselves)."""
    for line in path.read_text().splitlines():
        if line.startswith("# @package"):
            return line.removeprefix("# @package").strip()
    return None

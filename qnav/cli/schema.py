"""Structured configs: the dataclasses Hydra validates every composed config against.

The commands' own configs live here; the groups are the library's own dataclasses (`qnav.sim`'s scenario and
reward, `qnav.agents.config`, `qnav.tracking.config`, `qnav.training.config`, ...), so a typo in a field name, a
wrong type or an unknown choice fails at composition, and `OmegaConf.to_object` runs their value checks before
any work.
"""

from __future__ import annotations

import secrets
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, OmegaConf

from qnav.agents.config import (
    CollectorConfig,
    DQNConfig,
    EpsilonConfig,
    NetworkConfig,
    check_device,
    check_positive,
    choice,
)
from qnav.baselines import BASELINES, Baseline, PotentialFieldConfig
from qnav.eval import protocol
from qnav.eval.metrics import POOL_IGNORE
from qnav.eval.protocol import DEV_SEEDS, REPORT_SEEDS, TUNE_SEEDS
from qnav.planning import PLANNERS, Mode, PlannerConfig
from qnav.sim.config import PRESETS, ConfigError, RewardConfig, ScenarioConfig
from qnav.tracking.config import Direction, StoreConfig, TrackingConfig
from qnav.training.config import TrainConfig

ROOT = Path(__file__).resolve().parents[2]
if not (ROOT / "conf" / "train.yaml").is_file():  # an installed qnav: the build put conf/ and sweeps/ here
    ROOT = Path(__file__).resolve().parents[1] / "_data"
CONF_DIR = str(ROOT / "conf")
SWEEPS_DIR = ROOT / "sweeps"  # `+sweep=<name>`: sweeps/<name>.yaml; `qnav tune space=<name>`: sweeps/tune/<name>.yaml


class PolicyKind(StrEnum):
    """What `qnav evaluate` runs: a brain, the paper's Q-table, or a baseline of `qnav.baselines`."""

    brain = "brain"
    tabular_q = "tabular_q"
    random = "random"
    greedy = "greedy"
    potential_field = "potential_field"


assert tuple(PolicyKind)[2:] == BASELINES  # every baseline is a policy


class PrunerKind(StrEnum):
    median = "median"  # Optuna's MedianPruner
    none = "none"  # every trial runs its whole budget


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
    clients: bool = True  # also each client's batched path at B > 1: Gymnasium make_vec, SB3, TorchRL GymWrapper
    output: str = "BENCHMARKS.sim.md"  # the table, written into the run dir

    def __post_init__(self) -> None:
        check_positive(self, "", "env_steps", "min_steps", "max_steps", "repeats", "threads")
        for i, batch in enumerate(self.batch_sizes):
            if batch <= 0:
                raise ConfigError(f"batch_sizes[{i}]: must be > 0, got {batch}")
        check_device("device", self.device)


@dataclass
class EvaluateConfig:
    scenario: ScenarioConfig = MISSING
    policy: PolicyKind = PolicyKind.brain  # brain, tabular_q, or a baseline: random, greedy, potential_field
    brain: str | None = None  # a brain folder or runs:/<run id>/brain (policy=brain); the Q-table folder (tabular_q)
    explore: float = 0.0  # epsilon while evaluating a brain: random actions at this rate (0: greedy)
    num_envs: int = protocol.NUM_ENVS  # worlds per seed, stepped together
    steps: int = protocol.STEPS  # recorded ticks per world and seed (continuing scenarios: raised to reach min_ticks)
    seeds: list[int] = field(default_factory=lambda: list(DEV_SEEDS))  # development seeds; disjoint from training
    burn_in: int | None = None  # unrecorded ticks first; null: 10,000 for a continuing scenario, else 0
    min_ticks: int = protocol.MIN_TICKS  # continuing scenarios: the fewest robot-ticks measured, all seeds together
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
        self.policy = choice(PolicyKind, self.policy, "policy")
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
        if self.planner.mode in PLANNERS and (self.policy != "brain" or self.brain):
            raise ConfigError(
                f"planner.mode: {self.planner.mode} chooses every action itself and would ignore policy= and brain=;"
                " drop them, or combine a policy with the path (planner.mode=waypoint, shield or arbitration)"
            )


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
    tracking: StoreConfig = field(default_factory=StoreConfig)
    tracking_uri: str | None = None  # deprecated alias of tracking.tracking_uri
    output: str = "comparison"  # file stem in the run dir: .csv, .md, .png

    def __post_init__(self) -> None:
        self.tracking.take_alias(self.tracking_uri)


@dataclass
class ReportConfig:
    """The paper's two experiments side by side: brains and baselines on each scenario, tables and Fig. 5."""

    scenarios: list[str] = field(default_factory=lambda: ["stationary", "dynamic"])
    overrides: dict[str, Any] = field(default_factory=dict)  # scenario fields on every preset: +overrides.max_steps=9
    brains: dict[str, str] = field(default_factory=dict)  # label -> brain folder or runs:/<id>/brain
    tables: dict[str, str] = field(default_factory=dict)  # label -> tabular_q folder (the paper's Algorithm 1)
    baselines: list[Baseline] = field(default_factory=lambda: list(Baseline))
    num_envs: int = protocol.NUM_ENVS
    steps: int = protocol.STEPS
    seeds: list[int] = field(default_factory=lambda: list(REPORT_SEEDS))
    gif_every: int = 4
    potential_field: PotentialFieldConfig = field(default_factory=PotentialFieldConfig)
    output: str = "docs/results"  # folder for results.md, results.csv and the pictures
    compile_sim: bool = False  # torch.compile the worlds: slow to build once, far faster ticks (BENCHMARKS.md)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    threads: int = 1
    progress: bool = True  # a progress bar per policy and scenario

    def __post_init__(self) -> None:
        check_positive(self, "", "num_envs", "steps", "gif_every", "threads")
        if not self.seeds:
            raise ConfigError("seeds: a report needs at least one seed")


class ParamKind(StrEnum):
    float = "float"
    int = "int"
    categorical = "categorical"


@dataclass
class ParamRange:
    """One dimension of a search space: `float` / `int` (low, high, log, step) or `categorical` (choices)."""

    type: ParamKind = ParamKind.float
    low: float | None = None
    high: float | None = None
    log: bool = False
    step: float | None = None
    choices: list[Any] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.type = choice(ParamKind, self.type, "type")
        if self.type is ParamKind.categorical:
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
    direction: Direction = Direction.maximize
    objective: Objective = field(default_factory=Objective)
    overrides: list[str] = field(default_factory=list)  # `qnav train` overrides every trial shares
    params: dict[str, ParamRange] = field(default_factory=dict)  # override key -> its range


@dataclass
class PrunerConfig:
    kind: PrunerKind = PrunerKind.median  # median (Optuna's MedianPruner) or none
    n_startup_trials: int = 3  # trials that are never pruned
    n_warmup_steps: int = 0  # interim evaluations of a trial before it may be pruned

    def __post_init__(self) -> None:
        self.kind = choice(PrunerKind, self.kind, "pruner.kind")


@dataclass
class TuneConfig:
    space: SearchSpace = MISSING
    n_trials: int = 20  # finished trials (complete or pruned) the study should hold; a rerun adds what is missing
    train: list[str] = field(default_factory=list)  # more `qnav train` overrides for every trial
    interim_every: int = 250_000  # frames between the interim evaluations the pruner judges
    pruner: PrunerConfig = field(default_factory=PrunerConfig)
    storage: str | None = None  # null: sqlite:///outputs/optuna.db (workers: journal:outputs/optuna.journal)
    seed: int = 0  # the sampler's
    worker: int = 0  # which worker this is: `qnav tune -m worker='range(4)'` runs 4 on one study (see tune.py)
    progress: bool = True  # Optuna's progress bar over the trials
    eval_seeds: list[int] = field(default_factory=lambda: list(TUNE_SEEDS))  # trials are scored on these
    tracking: TrackingConfig = field(default_factory=TrackingConfig)

    def __post_init__(self) -> None:
        check_positive(self, "", "n_trials")
        if self.worker < 0:
            raise ConfigError(f"worker: must be >= 0, got {self.worker}")
        if self.interim_every < 0:
            raise ConfigError(f"interim_every: must be >= 0, got {self.interim_every}")
        if not self.eval_seeds:
            raise ConfigError("eval_seeds: a trial needs at least one evaluation seed")
        shared = sorted(set(self.eval_seeds) & set(REPORT_SEEDS))
        if shared:  # metrics.md: a tuner's seeds are disjoint from the ones reports use
            raise ConfigError(f"eval_seeds: {shared} are report seeds ({report_seed_range()}): choose others")


@dataclass
class UIConfig:
    experiment: str | None = None  # its runs table is the URL printed; null: the qnav experiment updated last
    host: str = "127.0.0.1"
    port: int = 5000
    tracking: StoreConfig = field(default_factory=StoreConfig)
    tracking_uri: str | None = None  # deprecated alias of tracking.tracking_uri
    startup_timeout: float = 60.0  # seconds to wait for the server to answer

    def __post_init__(self) -> None:
        self.tracking.take_alias(self.tracking_uri)
        check_positive(self, "", "port", "startup_timeout")


def report_seed_range() -> str:
    return f"{REPORT_SEEDS[0]}-{REPORT_SEEDS[-1]}"


class LauncherKind(StrEnum):
    """Where a study's training jobs run: Hydra's launchers (`hydra/launcher=<name>`)."""

    basic = "basic"  # one after another, in a `qnav train -m` process of their own
    joblib = "joblib"  # in parallel on this machine (`launcher_overrides=[hydra.launcher.n_jobs=2]`)
    submitit_local = "submitit_local"
    slurm = "slurm"  # as SLURM jobs (conf/hydra/launcher/slurm.yaml)


@dataclass
class StudySpec:
    """A question put to the platform (`conf/study/<name>.yaml`): its arms, how many training seeds each gets and
    where they are judged, all fixed before anything runs (metrics.md)."""

    name: str = MISSING  # the study's folder (outputs/study/<name>) and MLflow parent run; a rerun resumes it
    arms: dict[str, list[str]] = field(default_factory=dict)  # learned arms: label -> its `qnav train` overrides
    baselines: list[Baseline] = field(default_factory=lambda: [Baseline.potential_field, Baseline.greedy])
    train_seeds: list[int] = field(default_factory=lambda: [0, 1, 2])  # each learned arm trains one brain per seed
    train: list[str] = field(default_factory=list)  # `qnav train` overrides every arm shares (before the arm's own)
    scenarios: list[str] = field(default_factory=list)  # presets judged on; empty: the reference arm's own scenario
    variants: dict[str, list[str]] = field(default_factory=dict)  # more judged scenarios: label -> `scenario...`
    # overrides as `qnav train` takes them (e.g. noisy: [scenario=stationary, scenario.sensor.range_noise=0.05])
    reference: str | None = None  # the arm the others are compared with first; null: the first arm
    trained_in: str | None = None  # share another study's training runs (its folder's train/): a sibling study
    # folder's name (outputs/study/<name>) or a folder, so that a study judging the same arms elsewhere reuses them
    ceiling: bool = True  # chase scenarios: also the privileged planner (`oracle`, qnav/planning/chase_oracle.py)
    # fixed methods beside the baselines: label -> `qnav evaluate` overrides of policy, planner and potential_field
    # (e.g. astar+dwa: [planner.mode=dwa]; potential_field+shield: [policy=potential_field, planner.mode=shield])
    methods: dict[str, list[str]] = field(default_factory=dict)
    # goal scenarios: each learned arm judged also with these (label -> planner overrides), as `<arm>+<label>`; an
    # arm's own method runs with its training run's planner there, and with its inputs (sensor.goal_inputs)
    planners: dict[str, list[str]] = field(default_factory=dict)
    metrics: list[str] = field(
        default_factory=lambda: ["reward_per_step", "targets_per_1k", "contacts_per_1k", "safety_rate"]
    )  # the figures tabulated and compared (the first one is the headline)

    def __post_init__(self) -> None:
        self.baselines = [choice(Baseline, b, f"study.baselines[{i}]") for i, b in enumerate(self.baselines)]
        if not self.arms and not self.baselines:
            raise ConfigError("study.arms: a study needs at least one arm or baseline")
        named = lambda label: bool(label) and all(c.isalnum() or c in "_-+." for c in label)
        if bad := [label for label in [*self.arms, *map(str, self.baselines)] if not named(label)]:
            raise ConfigError(f"study.arms: {bad[0]!r} is no name for an arm (letters, digits, _-+. only)")
        for group, entries, prefixes in (
            ("variants", self.variants, ("scenario",)),
            ("methods", self.methods, ("policy", "planner", "potential_field")),
            ("planners", self.planners, ("planner.",)),
        ):
            for label, overrides in entries.items():
                if not named(label):
                    raise ConfigError(f"study.{group}: {label!r} is no name (letters, digits, _-+. only)")
                if bad := [o for o in overrides if not o.lstrip("+~").startswith(prefixes)]:
                    raise ConfigError(f"study.{group}.{label}: {bad} are not {' or '.join(prefixes)} overrides")
        if clash := sorted(set(self.variants) & set(self.scenarios)):
            raise ConfigError(f"study.variants: {clash} name a preset of study.scenarios")
        names = [*self.arms, *map(str, self.baselines), *self.methods]
        names += [f"{arm}+{label}" for arm in self.arms for label in self.planners]
        if clash := sorted({name for name in names if names.count(name) > 1}):
            raise ConfigError(f"study: {clash} name more than one arm, baseline or method")
        if self.arms and not self.train_seeds:
            raise ConfigError("study.train_seeds: a learned arm needs at least one training seed")
        if len(set(self.train_seeds)) != len(self.train_seeds):
            raise ConfigError(f"study.train_seeds: {self.train_seeds} repeats a seed")
        if self.trained_in is not None and self.trained_in in ("", self.name):
            raise ConfigError(f"study.trained_in: {self.trained_in!r} is no other study (null: this study's own)")
        if self.reference is not None and self.reference not in self.arms:
            raise ConfigError(f"study.reference: {self.reference!r} is not one of the arms {sorted(self.arms)}")
        if not self.metrics:
            raise ConfigError("study.metrics: a study compares at least one figure")


@dataclass
class StudyConfig:
    """`qnav study`: train every arm's seeds, evaluate every brain and baseline on the same report seeds, and
    write the paired comparison (docs/metrics.md, "The protocol")."""

    study: StudySpec = MISSING
    seeds: list[int] = field(default_factory=lambda: list(REPORT_SEEDS))  # the report seeds every arm is judged on
    num_envs: int = protocol.NUM_ENVS  # worlds per evaluation seed
    steps: int = protocol.STEPS  # recorded ticks per world (continuing scenarios: raised to reach min_ticks)
    burn_in: int | None = None  # null: 10,000 ticks for a continuing scenario, else 0
    min_ticks: int = protocol.MIN_TICKS  # continuing scenarios: the fewest robot-ticks measured, all seeds together
    launcher: LauncherKind = LauncherKind.basic  # where the training jobs run
    launcher_overrides: list[str] = field(default_factory=list)  # e.g. [hydra.launcher.n_jobs=2]
    retrain: bool = False  # train again even where a finished run of the same config and commit exists
    compile_sim: bool = True  # torch.compile the evaluation worlds (a build once, far faster ticks)
    device: str = "cpu"
    threads: int = 1
    output: str | None = None  # also copy the report into this folder (e.g. docs/results/studies/<name>)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    progress: bool = True  # progress bars over the training jobs and the evaluations

    def __post_init__(self) -> None:
        self.launcher = choice(LauncherKind, self.launcher, "launcher")
        check_positive(self, "", "num_envs", "steps", "min_ticks", "threads")
        check_device("device", self.device)
        if not self.seeds:
            raise ConfigError("seeds: a study is judged on at least one evaluation seed")
        if len(set(self.seeds)) != len(self.seeds):
            raise ConfigError(f"seeds: {self.seeds} repeats a seed")
        if self.burn_in is not None and self.burn_in < 0:
            raise ConfigError(f"burn_in: must be >= 0 or null, got {self.burn_in}")

    @property
    def seed_set(self) -> str:
        """Which of metrics.md's two sets the evaluation seeds belong to."""
        development = set(self.seeds) & {*DEV_SEEDS, *TUNE_SEEDS}
        if not development:
            return "report"
        return "development" if development == set(self.seeds) else "mixed"


SWEEP_COMMANDS = ("train", "evaluate")  # the commands that take `-m +sweep=<name>`
SCHEMAS = {  # primary config -> its dataclass (conf/<name>.yaml lists <name>_schema first)
    "demo": DemoConfig,
    "bench": BenchConfig,
    "train": TrainConfig,
    "evaluate": EvaluateConfig,
    "compare": CompareConfig,
    "report": ReportConfig,
    "tune": TuneConfig,
    "ui": UIConfig,
    "study": StudyConfig,
}


def register(command: str = "train") -> None:
    """Put the schemas, the scenario presets (and, for the sweepable commands, the sweeps) into Hydra's
    ConfigStore."""
    # run dirs end in a token of their own: two commands started in the same second never share one
    OmegaConf.register_new_resolver("qnav_run_id", lambda: secrets.token_hex(2), use_cache=True, replace=True)
    cs = ConfigStore.instance()
    for name, preset in PRESETS.items():  # the `scenario` group is qnav.sim's presets, the one place they are set
        cs.store(group="scenario", name=name, node=preset)
    cs.store(group="reward", name="schema", node=RewardConfig, package="scenario.reward")
    for config_name, node in SCHEMAS.items():
        cs.store(name=f"{config_name}_schema", node=node)
    for group, node in [
        ("network", NetworkConfig),
        ("epsilon", EpsilonConfig),
        ("algo", DQNConfig),
        ("collector", CollectorConfig),
        ("tracking", TrackingConfig),
    ]:
        cs.store(group=group, name="schema", node=node)
    if command in SWEEP_COMMANDS:  # sweep definitions live in the top-level sweeps/, beside conf/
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

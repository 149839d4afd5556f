"""Typed settings of the learning side: network topology, exploration schedule, the algorithm, how frames are
collected and how training shapes the reward; and the value checks every config of qnav shares."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from enum import Enum, StrEnum
from typing import Any, TypeVar

from qnav.sim import ConfigError, ScenarioConfig

E = TypeVar("E", bound=Enum)


def check(condition: bool, name: str, message: str) -> None:
    """`ConfigError("<name>: <message>")` unless `condition`: one line naming the field."""
    if not condition:
        raise ConfigError(f"{name}: {message}")


def check_positive(owner: Any, prefix: str, *names: str) -> None:
    """`ConfigError` naming the first of `owner`'s fields `names` that is not > 0."""
    for name in names:
        check(getattr(owner, name) > 0, f"{prefix}{name}", f"must be > 0, got {getattr(owner, name)}")


def choice_error(name: str, value: Any, choices: type[Enum]) -> str:
    """The one line a value that is none of a choice field's members gets: `policy: unknown policy 'x' (...)`."""
    members = ", ".join(choices.__members__)
    return f"{name}: unknown {name.rsplit('.', 1)[-1]} {value!r} (choose from {members})"


def choice(choices: type[E], value: Any, name: str) -> E:
    """`value` as a member of the enum `choices`, else a `ConfigError` listing them (OmegaConf checks a
    composed config's enum fields itself; this covers dataclasses built in Python)."""
    try:
        return choices(value)
    except ValueError:
        raise ConfigError(choice_error(name, value, choices)) from None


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


class Activation(StrEnum):
    logsig = "logsig"  # MATLAB's log-sigmoid, i.e. the logistic 1 / (1 + e^-x): the paper's activation
    relu = "relu"
    tanh = "tanh"
    elu = "elu"


class Output(StrEnum):
    identity = "identity"
    sigmoid = "sigmoid"  # the paper's log-sigmoid output: Q bounded in (0, 1)


class Head(StrEnum):
    plain = "plain"
    dueling = "dueling"  # V(s) + A(s, a) - mean_a A(s, a)


@dataclass
class NetworkConfig:
    """An MLP Q-network: obs_dim -> hidden... -> 4."""

    name: str = "paper_linear"
    hidden: list[int] = field(default_factory=lambda: [264, 250])
    activation: Activation = Activation.logsig
    output: Output = Output.identity
    head: Head = Head.plain

    def __post_init__(self) -> None:
        self.activation, self.output, self.head = Activation(self.activation), Output(self.output), Head(self.head)
        check(len(self.hidden) > 0, "network.hidden", "needs at least one hidden layer")
        for i, width in enumerate(self.hidden):
            check(width > 0, f"network.hidden[{i}]", f"must be > 0, got {width}")


class Schedule(StrEnum):
    constant = "constant"
    linear = "linear"
    exponential = "exponential"


@dataclass
class EpsilonConfig:
    """Exploration rate over collected frames: constant, linear, or exponential decay from start to end."""

    name: str = "linear"
    schedule: Schedule = Schedule.linear
    start: float = 1.0
    end: float = 0.05
    frames: int = 200_000  # linear: frames to reach `end`; exponential: time constant (e-folding frames)

    def __post_init__(self) -> None:
        self.schedule = Schedule(self.schedule)
        for key in ("start", "end"):
            value = getattr(self, key)
            check(0 <= value <= 1, f"epsilon.{key}", f"must be in [0, 1], got {value}")
        check(self.frames > 0, "epsilon.frames", f"must be > 0, got {self.frames}")

    def value(self, frames: int) -> float:
        import math

        if self.schedule is Schedule.constant:
            return self.start
        if self.schedule is Schedule.linear:
            return self.start + (self.end - self.start) * min(1.0, frames / self.frames)
        return self.end + (self.start - self.end) * math.exp(-frames / self.frames)


class AlgoKind(StrEnum):
    dqn = "dqn"  # Q-learning with a network: the paper's Algorithm 2
    tabular_q = "tabular_q"  # Q-learning with a table: the paper's Algorithm 1, a baseline


class Optimizer(StrEnum):
    sgd = "sgd"  # the paper's back-propagation
    adam = "adam"


class TargetUpdate(StrEnum):
    hard = "hard"  # copy every `hard_every` updates
    soft = "soft"  # Polyak averaging with `tau`


class Loss(StrEnum):
    l2 = "l2"  # the paper's squared error
    smooth_l1 = "smooth_l1"


class LRSchedule(StrEnum):
    constant = "constant"
    linear = "linear"  # lr -> lr * lr_end over the run's updates
    cosine = "cosine"  # half a cosine from lr to lr * lr_end over the run's updates


@dataclass
class DQNConfig:
    """Q-learning with a network (the paper's Algorithm 2): replay memory, target network, epsilon-greedy."""

    name: str = "dqn"
    kind: AlgoKind = AlgoKind.dqn  # dqn, or tabular_q: the paper's Algorithm 1 (a baseline; gamma, alpha, total_frames)
    gamma: float = 0.98  # discount (the paper's is 0.9; docs/results/agent.md measures the two)
    optimizer: Optimizer = Optimizer.adam
    lr: float = 5e-4  # learning rate (paper 0.005 with SGD)
    replay_capacity: int = 200_000  # replay memory D, transitions
    batch_size: int = 512  # minibatch sampled from D per update (larger ones use a core better: BENCHMARKS.md)
    updates_per_batch: int = 12  # gradient steps per collected batch (12 x 512 per 2048 frames: 3 samples a frame)
    warmup_frames: int = 10_000  # frames collected before the first update
    target_update: TargetUpdate = TargetUpdate.hard
    hard_every: int = 500  # updates between target copies (hard)
    tau: float = 0.005  # Polyak weight (soft)
    double_dqn: bool = True
    n_step: int = 3  # n-step returns (TorchRL's MultiStep over each collected batch); 1: one-step TD
    loss: Loss = Loss.smooth_l1
    grad_clip: float | None = 10.0  # max gradient norm; null = none
    total_frames: int = 8_000_000  # `make train`'s budget (its wall time: README.md, BENCHMARKS.md)
    alpha: float = 0.1  # tabular_q: the table's learning rate
    lr_schedule: LRSchedule = LRSchedule.constant  # lr over the run's updates, stepped after each one
    lr_end: float = 0.1  # linear, cosine: the last update's lr as a fraction of `lr`
    ema_decay: float = 0.0  # > 0: the brain is a moving average of the weights, this decay per update; 0: the last
    prioritized: bool = False  # prioritised replay (Schaul et al. 2016): sample by |TD error|, importance-weighted
    priority_alpha: float = 0.6  # prioritized: P(i) ~ (|TD error| + priority_eps) ^ priority_alpha; 0: uniform
    priority_beta: float = 0.4  # prioritized: importance-weight exponent at the first frame
    priority_beta_end: float = 1.0  # prioritized: ... annealed linearly to this at total_frames (= beta: constant)
    priority_eps: float = 1e-6  # prioritized: added to |TD error|, so no transition's chance is zero
    compile_update: bool | None = None  # the update as one compiled graph; null: if the run makes 5,000+ updates

    def __post_init__(self) -> None:
        self.kind = choice(AlgoKind, self.kind, "algo.kind")
        self.optimizer, self.loss = Optimizer(self.optimizer), Loss(self.loss)
        self.target_update = TargetUpdate(self.target_update)
        self.lr_schedule = choice(LRSchedule, self.lr_schedule, "algo.lr_schedule")
        check(0 < self.alpha <= 1, "algo.alpha", f"must be in (0, 1], got {self.alpha}")
        check(0 <= self.gamma <= 1, "algo.gamma", f"must be in [0, 1], got {self.gamma}")
        check(self.lr > 0, "algo.lr", f"must be > 0, got {self.lr}")
        for key in ("lr_end", "priority_alpha", "priority_beta", "priority_beta_end"):
            check(0 <= getattr(self, key) <= 1, f"algo.{key}", f"must be in [0, 1], got {getattr(self, key)}")
        check(0 <= self.ema_decay < 1, "algo.ema_decay", f"must be in [0, 1), got {self.ema_decay}")
        check(self.priority_eps > 0, "algo.priority_eps", f"must be > 0, got {self.priority_eps}")
        check(0 < self.tau <= 1, "algo.tau", f"must be in (0, 1], got {self.tau}")
        for key in ("replay_capacity", "batch_size", "updates_per_batch", "hard_every", "total_frames", "n_step"):
            check(getattr(self, key) > 0, f"algo.{key}", f"must be > 0, got {getattr(self, key)}")
        check(
            self.replay_capacity >= self.batch_size,
            "algo.replay_capacity",
            f"must hold at least one minibatch (algo.batch_size={self.batch_size}), got {self.replay_capacity}",
        )
        check(self.warmup_frames >= 0, "algo.warmup_frames", f"must be >= 0, got {self.warmup_frames}")
        if self.grad_clip is not None:
            check(self.grad_clip > 0, "algo.grad_clip", f"must be > 0 or null, got {self.grad_clip}")

    def lr_factor(self, progress: float) -> float:
        """`lr_schedule`'s multiplier of `lr` at `progress` (done updates / the run's updates), 1 to `lr_end`."""
        import math

        progress = min(1.0, progress)
        if self.lr_schedule is LRSchedule.linear:
            return 1.0 + (self.lr_end - 1.0) * progress
        if self.lr_schedule is LRSchedule.cosine:
            return self.lr_end + (1.0 - self.lr_end) * 0.5 * (1.0 + math.cos(math.pi * progress))
        return 1.0

    def beta(self, frames: int) -> float:
        """The importance-weight exponent after `frames` collected: `priority_beta` to `priority_beta_end`."""
        return self.priority_beta + (self.priority_beta_end - self.priority_beta) * min(1.0, frames / self.total_frames)


@dataclass
class CollectorConfig:
    num_envs: int = 128  # worlds stepped together (one TorchRL env of batch [num_envs])
    frames_per_batch: int = 2048  # frames per collector batch (num_envs x steps per world)
    compile_sim: bool = True  # torch.compile the simulator's tick (built once, cached after: BENCHMARKS.md)
    device: str = "cpu"
    workers: int = 1  # n processes collect while this one updates (qnav/agents/pipeline.py); 0: collect between updates

    def __post_init__(self) -> None:
        check_positive(self, "collector.", "num_envs", "frames_per_batch")
        if self.workers < 0:
            raise ConfigError(f"collector.workers: must be >= 0, got {self.workers}")
        if self.workers and self.frames_per_batch % self.workers:  # each process collects an equal part
            raise ConfigError(
                f"collector.frames_per_batch: must split evenly over collector.workers={self.workers}, "
                f"got {self.frames_per_batch}"
            )
        check_device("collector.device", self.device)


@dataclass
class ShapingConfig:
    """Reward shaping for training only: the final evaluation, `qnav evaluate` and every report score the
    scenario's own reward, so a shaped brain is compared with the baselines on equal terms."""

    safety_scale: float = 1.0  # multiplies the scenario's reward.safety_penalty while training (0: none)
    safety_step: float = 0.0  # added to the scenario's reward.safety_step (a flat cost per step inside d_safe)
    obstacle_scale: float = 1.0  # multiplies the scenario's reward.obstacle (the cost of a contact) while training
    wall_step: float = 0.0  # subtracted from the scenario's reward.wall (a cost per step in wall contact)
    idle_step: float = 0.0  # subtracted from the scenario's reward.idle (a cost per step slower than idle_speed)

    def __post_init__(self) -> None:
        for name in ("safety_scale", "safety_step", "obstacle_scale", "wall_step", "idle_step"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"shaping.{name}: must be >= 0, got {getattr(self, name)}")

    def apply(self, scenario: ScenarioConfig) -> ScenarioConfig:
        """`scenario` as trained on."""
        if self == ShapingConfig():
            return scenario
        reward = replace(
            scenario.reward,
            safety_penalty=scenario.reward.safety_penalty * self.safety_scale,
            safety_step=scenario.reward.safety_step + self.safety_step,
            obstacle=scenario.reward.obstacle * self.obstacle_scale,
            wall=scenario.reward.wall - self.wall_step,
            idle=scenario.reward.idle - self.idle_step,
        )
        return replace(scenario, reward=reward)


__all__ = [
    "AlgoKind",
    "CollectorConfig",
    "ConfigError",
    "DQNConfig",
    "EpsilonConfig",
    "LRSchedule",
    "NetworkConfig",
    "ShapingConfig",
]

"""Typed settings of the learning side: network topology, exploration schedule, the DQN algorithm."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

from qnav.sim.config import ConfigError, _check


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
        _check(len(self.hidden) > 0, "network.hidden", "needs at least one hidden layer")
        for i, width in enumerate(self.hidden):
            _check(width > 0, f"network.hidden[{i}]", f"must be > 0, got {width}")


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
            _check(0 <= value <= 1, f"epsilon.{key}", f"must be in [0, 1], got {value}")
        _check(self.frames > 0, "epsilon.frames", f"must be > 0, got {self.frames}")

    def value(self, frames: int) -> float:
        import math

        if self.schedule is Schedule.constant:
            return self.start
        if self.schedule is Schedule.linear:
            return self.start + (self.end - self.start) * min(1.0, frames / self.frames)
        return self.end + (self.start - self.end) * math.exp(-frames / self.frames)


class Optimizer(StrEnum):
    sgd = "sgd"  # the paper's back-propagation
    adam = "adam"


class TargetUpdate(StrEnum):
    hard = "hard"  # copy every `hard_every` updates
    soft = "soft"  # Polyak averaging with `tau`


class Loss(StrEnum):
    l2 = "l2"  # the paper's squared error
    smooth_l1 = "smooth_l1"


@dataclass
class DQNConfig:
    """Q-learning with a network (the paper's Algorithm 2): replay memory, target network, epsilon-greedy."""

    name: str = "dqn"
    kind: str = "dqn"  # dqn, or tabular_q: the paper's Algorithm 1 (a baseline; uses gamma, alpha, total_frames)
    gamma: float = 0.98  # discount (paper 0.9; 0.98 more than doubles reward per step here: docs/results)
    optimizer: Optimizer = Optimizer.adam
    lr: float = 5e-4  # learning rate (paper 0.005 with SGD)
    replay_capacity: int = 200_000  # replay memory D, transitions
    batch_size: int = 512  # minibatch sampled from D per update (512 uses a core 1.34x better than 256 per sample)
    updates_per_batch: int = 12  # gradient steps per collected batch (12 x 512 per 2048 frames: 3 samples a frame)
    warmup_frames: int = 10_000  # frames collected before the first update
    target_update: TargetUpdate = TargetUpdate.hard
    hard_every: int = 500  # updates between target copies (hard)
    tau: float = 0.005  # Polyak weight (soft)
    double_dqn: bool = True
    n_step: int = 3  # n-step returns (TorchRL's MultiStep over each collected batch); 1: one-step TD
    loss: Loss = Loss.smooth_l1
    grad_clip: float | None = 10.0  # max gradient norm; null = none
    total_frames: int = 8_000_000  # about 10 minutes with a collector process on this 2-core machine
    alpha: float = 0.1  # tabular_q: the table's learning rate

    def __post_init__(self) -> None:
        self.optimizer, self.loss = Optimizer(self.optimizer), Loss(self.loss)
        self.target_update = TargetUpdate(self.target_update)
        _check(self.kind in ("dqn", "tabular_q"), "algo.kind", f"must be dqn or tabular_q, got {self.kind!r}")
        _check(0 < self.alpha <= 1, "algo.alpha", f"must be in (0, 1], got {self.alpha}")
        _check(0 <= self.gamma <= 1, "algo.gamma", f"must be in [0, 1], got {self.gamma}")
        _check(self.lr > 0, "algo.lr", f"must be > 0, got {self.lr}")
        _check(0 < self.tau <= 1, "algo.tau", f"must be in (0, 1], got {self.tau}")
        for key in ("replay_capacity", "batch_size", "updates_per_batch", "hard_every", "total_frames", "n_step"):
            _check(getattr(self, key) > 0, f"algo.{key}", f"must be > 0, got {getattr(self, key)}")
        _check(
            self.replay_capacity >= self.batch_size,
            "algo.replay_capacity",
            f"must hold at least one minibatch (algo.batch_size={self.batch_size}), got {self.replay_capacity}",
        )
        _check(self.warmup_frames >= 0, "algo.warmup_frames", f"must be >= 0, got {self.warmup_frames}")
        if self.grad_clip is not None:
            _check(self.grad_clip > 0, "algo.grad_clip", f"must be > 0 or null, got {self.grad_clip}")


__all__ = ["ConfigError", "DQNConfig", "EpsilonConfig", "NetworkConfig"]

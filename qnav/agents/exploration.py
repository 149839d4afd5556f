"""Epsilon-greedy exploration whose rate follows a schedule of collected frames."""

from __future__ import annotations

import torch
from torchrl.data import TensorSpec
from torchrl.modules import EGreedyModule

from qnav.agents.config import EpsilonConfig


class ScheduledEGreedy(EGreedyModule):
    """TorchRL's `EGreedyModule` with `eps = schedule(frames)`: constant, linear or exponential.

    `step(frames)` sets the rate in O(1) (the parent loops once per frame) and counts frames in a buffer,
    so the exploration step is saved and restored with the module's state dict.
    """

    def __init__(self, spec: TensorSpec, schedule: EpsilonConfig, device: torch.device | None = None) -> None:
        super().__init__(spec, eps_init=schedule.start, eps_end=schedule.end, annealing_num_steps=1, device=device)
        self.schedule = schedule
        self.register_buffer("frames", torch.zeros((), dtype=torch.int64, device=device))
        self.eps.data.fill_(schedule.value(0))

    def step(self, frames: int = 1) -> None:
        self.frames += frames
        self.eps.data.fill_(self.schedule.value(int(self.frames)))

"""Prioritised replay's sampler (Schaul et al. 2016, proportional): a TorchRL `Sampler` on a priority vector.

TorchRL's own `PrioritizedSampler` keeps its sum and min trees in TorchRL's C++ extension, which the pinned
torchrl 0.14.1 wheel cannot load against torch 2.13 (an undefined symbol). This one follows its rules in plain
torch: priority p_i = (|TD error| + eps) ^ alpha, new transitions get the largest priority written so far,
P(i) = p_i / sum p, importance weights (p_i / min p) ^ -beta (at most 1). Its draws come from torch's global
generator, as the uniform sampler's do, so a checkpoint's `torch_rng` covers them; its state is two tensors.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torchrl.data.replay_buffers.samplers import Sampler


class PrioritySampler(Sampler):
    """Samples a transition with probability proportional to its priority (kept on the CPU)."""

    reduction = "max"  # what TensorDictReplayBuffer reduces a transition's several priorities with

    def __init__(self, capacity: int, alpha: float, beta: float, eps: float) -> None:
        self.alpha, self.beta, self.eps = alpha, beta, eps
        self.priorities = torch.zeros(capacity)  # (raw + eps) ^ alpha per slot; 0: never written
        self.max_priority = torch.tensor(1.0)  # the largest raw priority written: a new transition's

    @property
    def default_priority(self) -> torch.Tensor:
        return self.max_priority

    def sample(self, storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        p = self.priorities[: len(storage)]
        index = torch.multinomial(p, batch_size, replacement=True)
        return index, {"priority_weight": (p[index] / p.min()).pow(-self.beta)}

    @torch.no_grad()
    def update_priority(self, index, priority, *, storage=None) -> None:
        index = torch.as_tensor(index, dtype=torch.long).cpu().reshape(-1)
        priority = torch.as_tensor(priority, dtype=torch.float32).detach().cpu().reshape(-1).expand(index.shape)
        self.max_priority = torch.maximum(self.max_priority, priority.max())
        self.priorities[index] = (priority + self.eps).pow(self.alpha)

    def mark_update(self, index, *, storage=None) -> None:  # the writer's call for new transitions
        self.update_priority(index, self.default_priority)

    def state_dict(self) -> dict:
        return {"priorities": self.priorities.clone(), "max_priority": self.max_priority.clone()}

    def load_state_dict(self, state_dict: dict) -> None:
        self.priorities = state_dict["priorities"].clone()
        self.max_priority = state_dict["max_priority"].clone()

    def _empty(self) -> None:
        self.priorities.zero_()
        self.max_priority = torch.tensor(1.0)

    def dumps(self, path) -> None:
        torch.save(self.state_dict(), Path(path) / "priorities.pt")

    def loads(self, path) -> None:
        self.load_state_dict(torch.load(Path(path) / "priorities.pt", weights_only=True))

"""Q-network topologies: the paper's 152-264-250-4 log-sigmoid MLP and its variants."""

from __future__ import annotations

import itertools

import torch
from torch import nn

from qnav.agents.config import Activation, Head, NetworkConfig, Output

ACTIVATIONS = {
    Activation.logsig: nn.Sigmoid,
    Activation.relu: nn.ReLU,
    Activation.tanh: nn.Tanh,
    Activation.elu: nn.ELU,
}


def _mlp(sizes: list[int], activation: Activation) -> list[nn.Module]:
    layers: list[nn.Module] = []
    for fan_in, fan_out in itertools.pairwise(sizes):
        layers += [nn.Linear(fan_in, fan_out), ACTIVATIONS[activation]()]
    return layers


class QNetwork(nn.Module):
    """obs (..., obs_dim) -> Q-values (..., n_actions)."""

    def __init__(self, spec: NetworkConfig, obs_dim: int, n_actions: int = 4) -> None:
        super().__init__()
        self.spec, self.obs_dim, self.n_actions = spec, obs_dim, n_actions
        self.body = nn.Sequential(*_mlp([obs_dim, *spec.hidden], spec.activation))
        width = spec.hidden[-1]
        self.head = nn.Linear(width, n_actions)
        self.value = nn.Linear(width, 1) if spec.head is Head.dueling else None
        self.squash = nn.Sigmoid() if spec.output is Output.sigmoid else nn.Identity()

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        features = self.body(observation)
        q = self.head(features)
        if self.value is not None:
            q = self.value(features) + q - q.mean(dim=-1, keepdim=True)
        return self.squash(q)

"""Q-network topologies, DQN assembly from TorchRL parts, epsilon schedules, the brain file."""

from qnav.agents.brain import Brain, BrainError, BrainFormatError, BrainMismatchError, load_brain, save_brain
from qnav.agents.config import DQNConfig, EpsilonConfig, NetworkConfig
from qnav.agents.networks import QNetwork

__all__ = [
    "Brain",
    "BrainError",
    "BrainFormatError",
    "BrainMismatchError",
    "DQNConfig",
    "EpsilonConfig",
    "NetworkConfig",
    "QNetwork",
    "load_brain",
    "save_brain",
]

"""DQN from TorchRL parts: QValueActor, scheduled epsilon-greedy, DQNLoss, target updater, optimizer."""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictSequential
from torchrl.modules import QValueActor
from torchrl.objectives import DQNLoss, HardUpdate, SoftUpdate

from qnav.agents.config import DQNConfig, EpsilonConfig, NetworkConfig, Optimizer, TargetUpdate
from qnav.agents.exploration import ScheduledEGreedy
from qnav.agents.networks import QNetwork
from qnav.envs.torchrl_env import NavigationEnv


def make_actor(env: NavigationEnv, spec: NetworkConfig) -> QValueActor:
    """Greedy Q-value actor: observation -> action_value -> action (categorical)."""
    network = QNetwork(spec, env.world.obs_dim, env.action_spec_unbatched.n).to(env.device)
    return QValueActor(network, in_keys=["observation"], spec=env.action_spec_unbatched)


def make_exploration(actor: QValueActor, env: NavigationEnv, schedule: EpsilonConfig):
    """The behaviour policy and its epsilon module (call `.step(frames)` after each collected batch)."""
    egreedy = ScheduledEGreedy(env.action_spec, schedule, device=env.device)
    return TensorDictSequential(actor, egreedy), egreedy


def make_loss(actor: QValueActor, algo: DQNConfig):
    """DQNLoss with a delayed (target) network and its updater; terminal transitions bootstrap nothing."""
    loss = DQNLoss(
        actor, loss_function=algo.loss.value, delay_value=True, double_dqn=algo.double_dqn, action_space="categorical"
    )
    loss.make_value_estimator(gamma=algo.gamma)
    if algo.target_update is TargetUpdate.hard:
        updater = HardUpdate(loss, value_network_update_interval=algo.hard_every)
    else:
        updater = SoftUpdate(loss, tau=algo.tau)
    return loss, updater


def make_optimizer(loss: DQNLoss, algo: DQNConfig) -> torch.optim.Optimizer:
    params = list(loss.parameters())  # the value network's; the target copy is held as buffers
    if algo.optimizer is Optimizer.sgd:
        return torch.optim.SGD(params, lr=algo.lr)
    return torch.optim.Adam(params, lr=algo.lr)


def update(loss: DQNLoss, optimizer: torch.optim.Optimizer, updater, sample, grad_clip: float | None) -> torch.Tensor:
    """One gradient step on a replay sample, then the target network's update; returns the detached loss."""
    loss_value = loss(sample)["loss"]
    optimizer.zero_grad(set_to_none=True)
    loss_value.backward()
    if grad_clip is not None:
        torch.nn.utils.clip_grad_norm_(optimizer.param_groups[0]["params"], grad_clip)
    optimizer.step()
    updater.step()
    return loss_value.detach()

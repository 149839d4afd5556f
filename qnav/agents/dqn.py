"""DQN from TorchRL parts: the env, QValueActor, scheduled epsilon-greedy, DQNLoss, target updater, optimizer,
replay memory and collector, each built by one function under its section (as TorchRL's sota-implementations'
utils modules do), shared by `qnav train`'s loop (`qnav.training.loop`) and `qnav bench-train`. The loop's
updates go through `Learner`: DQNLoss's update on plain tensors, one compiled graph, on the same parameters and
optimizer state (`update` is the TorchRL path it replaced, which `qnav bench-train` and the tests compare with)."""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, NamedTuple

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torch.func import functional_call, grad_and_value
from torch.optim.lr_scheduler import LambdaLR
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.modules import QValueActor
from torchrl.objectives import DQNLoss, HardUpdate, SoftUpdate

from qnav.agents.config import (
    CollectorConfig,
    DQNConfig,
    EpsilonConfig,
    Loss,
    LRSchedule,
    NetworkConfig,
    Optimizer,
    TargetUpdate,
)
from qnav.agents.exploration import ScheduledEGreedy
from qnav.agents.networks import QNetwork
from qnav.agents.pipeline import PipelinedCollector
from qnav.agents.replay import PrioritySampler
from qnav.envs.torchrl_env import NavigationEnv
from qnav.sim import ScenarioConfig

if TYPE_CHECKING:
    from qnav.planning import PlannerConfig

# ====================================================================
# Transitions
# --------------------------------------------------------------------
STORED_KEYS = (  # what a transition keeps in the replay memory
    "observation",
    "action",
    ("next", "observation"),
    ("next", "reward"),
    ("next", "done"),
    ("next", "terminated"),
)


def n_step_transitions(batch: TensorDictBase, gamma: float, n_steps: int) -> TensorDict:
    """A collected [worlds, time] batch -> its flat n-step transitions: each one's reward is the discounted sum
    of up to `n_steps` rewards (a window stops at the batch's end and after the first done), its next
    observation the one they lead to, its done flags those of the window's last step (so a window that ends in a
    termination bootstraps nothing), and `steps_to_next_obs` their number. TorchRL's `MultiStep` computes the
    same rewards and observations over a tensordict per call (and keeps the first step's flags); here they are
    a few tensor operations on the batch's own tensors."""
    nxt = batch["next"]
    reward, done = nxt["reward"], nxt["done"].squeeze(-1)  # (worlds, time, 1), (worlds, time)
    ticks = done.shape[-1]
    total, steps, open_ = reward.clone(), torch.ones_like(done, dtype=torch.long), ~done
    for k in range(1, n_steps):  # step t + k counts where no done came in t .. t + k - 1
        discount = torch.tensor(gamma**k, dtype=reward.dtype)
        total[:, : ticks - k] += discount * reward[:, k:] * open_[:, : ticks - k, None]
        steps[:, : ticks - k] += open_[:, : ticks - k]
        open_ = open_[:, : ticks - k] & ~done[:, k:]
    # the window's last step, as a row of the flattened batch: world * ticks + tick + steps - 1
    last = (torch.arange(done.numel(), device=steps.device) + steps.reshape(-1) - 1).contiguous()
    rows = lambda x: x.reshape(done.numel(), *x.shape[2:])
    flat = {key: rows(batch[key]) for key in ("observation", "action")}
    flat["steps_to_next_obs"] = rows(steps)
    flat["next"] = {key: rows(nxt[key]).index_select(0, last) for key in ("observation", "done", "terminated")}
    flat["next"]["reward"] = rows(total)
    return TensorDict(flat, [done.numel()])


def make_transitions(algo: DQNConfig) -> Callable[[TensorDictBase], TensorDictBase]:
    """Collected batch (worlds, time) -> the flat transitions the replay memory stores: one-step, or with
    `algo.n_step > 1` n-step returns (`n_step_transitions`) and the steps each spans (the update discounts by
    gamma^k). Applied in the loop rather than as the collector's postproc, so the logged rewards stay per tick."""
    if algo.n_step == 1:
        return lambda batch: batch.reshape(-1).select(*STORED_KEYS)
    return functools.partial(n_step_transitions, gamma=algo.gamma, n_steps=algo.n_step)


# ====================================================================
# Environment
# --------------------------------------------------------------------
def make_env(
    scenario: ScenarioConfig,
    num_envs: int,
    device: str = "cpu",
    seed: int | None = None,
    compile_sim: bool = False,
    guide: PlannerConfig | None = None,
    threads: int | None = None,
) -> NavigationEnv:
    """The batched TorchRL env; `guide` (a waypoint planner's config, `planner.*`) attaches the goal task's guide:
    the robot chases its waypoints. Module-level and picklable through `functools.partial`, so a collector process
    can build its own copy; `threads` sets its torch threads."""
    if threads is not None:
        torch.set_num_threads(threads)
    env = NavigationEnv(scenario, num_envs, device=device, seed=seed, compile_sim=compile_sim)
    if guide is not None:
        from qnav.planning import Guide

        env.world.attach(
            Guide(env.world, guide.resolution, guide.lookahead, True, guide.map_obstacles, guide.map_margin)
        )
    return env


def env_factories(workers: int, *args, seed: int = 0, **kwargs) -> list[Callable[[], NavigationEnv]]:
    """`make_env(*args, seed=seed + i, **kwargs)` for each collector process i, picklable."""
    return [functools.partial(make_env, *args, seed=seed + i, **kwargs) for i in range(workers)]


# ====================================================================
# Model and exploration
# --------------------------------------------------------------------
def make_actor(env: NavigationEnv, spec: NetworkConfig) -> QValueActor:
    """Greedy Q-value actor: observation -> action_value -> action (categorical)."""
    network = QNetwork(spec, env.world.obs_dim, env.action_spec_unbatched.n).to(env.device)
    return QValueActor(network, in_keys=["observation"], spec=env.action_spec_unbatched)


def make_exploration(actor: QValueActor, env: NavigationEnv, schedule: EpsilonConfig):
    """The behaviour policy and its epsilon module (call `.step(frames)` after each collected batch)."""
    egreedy = ScheduledEGreedy(env.action_spec, schedule, device=env.device)
    return TensorDictSequential(actor, egreedy), egreedy


# ====================================================================
# Loss, optimizer, replay memory
# --------------------------------------------------------------------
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


def planned_updates(algo: DQNConfig, frames_per_batch: int) -> int:
    """The gradient steps of a whole run: `updates_per_batch` after each collector batch from `warmup_frames` on."""
    batches = -(-algo.total_frames // frames_per_batch)
    first = max(1, -(-algo.warmup_frames // frames_per_batch))  # the first batch that ends at or past warm-up
    return max(0, batches - first + 1) * algo.updates_per_batch


COMPILE_PAYS_AFTER = 5_000  # updates: the compile (10-30 s) costs less than what its graph saves (2-3 ms each)


def compiles_update(algo: DQNConfig, updates: int) -> bool:
    """Whether `Learner` compiles its update: `algo.compile_update`, or if unset, for a run of `updates` updates
    or more (a tiny run, a test's, would spend more on the compile than it saves)."""
    return updates >= COMPILE_PAYS_AFTER if algo.compile_update is None else algo.compile_update


def make_lr_schedule(optimizer: torch.optim.Optimizer, algo: DQNConfig, updates: int) -> LambdaLR | None:
    """`algo.lr_schedule` over `updates` gradient steps (`update` steps it), then held at its end; None: constant."""
    if algo.lr_schedule is LRSchedule.constant:
        return None
    return LambdaLR(optimizer, lambda step: algo.lr_factor(step / max(updates, 1)))


def make_weight_average(network: QNetwork, algo: DQNConfig) -> AveragedModel | None:
    """`algo.ema_decay` > 0: an exponential moving average of the online network's weights (torch's
    `AveragedModel`), updated after each gradient step; the brain saved and evaluated is its `.module`, while the
    online network goes on acting and learning. None: the brain is the last weights."""
    if algo.ema_decay == 0:
        return None
    return AveragedModel(network, multi_avg_fn=get_ema_multi_avg_fn(algo.ema_decay))


def make_replay(algo: DQNConfig, device: str | torch.device = "cpu") -> TensorDictReplayBuffer:
    """The replay memory D: `replay_capacity` transitions, minibatches of `batch_size`: uniform, or with
    `algo.prioritized` by priority (`PrioritySampler`; each minibatch carries its importance weights as
    `priority_weight`, which DQNLoss weighs its mean with; `write_priorities` after each update)."""
    storage = LazyTensorStorage(algo.replay_capacity, device=device)
    if not algo.prioritized:
        return TensorDictReplayBuffer(storage=storage, batch_size=algo.batch_size)
    sampler = PrioritySampler(algo.replay_capacity, algo.priority_alpha, algo.priority_beta, algo.priority_eps)
    return TensorDictReplayBuffer(storage=storage, sampler=sampler, batch_size=algo.batch_size)


def write_priorities(replay: TensorDictReplayBuffer, sample: TensorDictBase) -> None:
    """Prioritised replay: each sampled transition's priority becomes its |TD error| (DQNLoss wrote the squared
    one into the sample as `td_error`); a uniform memory has none to write."""
    if isinstance(replay.sampler, PrioritySampler):
        replay.update_priority(sample["index"], sample["td_error"].sqrt())


def replay_state(replay: TensorDictReplayBuffer) -> dict:
    """The filled part of the replay memory, its write position and (prioritised) its priorities, for a
    checkpoint (a state_dict of the buffer would hold the whole preallocated capacity)."""
    n, data = len(replay), {}
    if n:  # torch.save writes a view's whole storage: a part is copied, a full memory saved as it is
        filled = replay.storage[:n]
        data = (filled.clone() if n < replay.storage.max_size else filled).to_dict()
    state = {"data": data, "cursor": replay.writer._cursor, "n": n}
    if isinstance(replay.sampler, PrioritySampler):
        state["sampler"] = replay.sampler.state_dict()
    return state


def load_replay_state(replay: TensorDictReplayBuffer, state: dict) -> None:
    """`replay` as `replay_state` saw it: the same transitions in the same slots, writing on where it left off."""
    if state["n"]:
        replay.extend(TensorDict.from_dict(state["data"], batch_size=[state["n"]]))
    replay.writer._cursor = state["cursor"]
    if "sampler" in state:  # after the refill, which gave every transition the default priority
        replay.sampler.load_state_dict(state["sampler"])


# ====================================================================
# Collector
# --------------------------------------------------------------------
def make_collector(
    env: NavigationEnv,
    policy: TensorDictModuleBase,
    settings: CollectorConfig,
    total_frames: int,
    seed: int = 0,
    guide: PlannerConfig | None = None,
    state: dict | None = None,
) -> Collector | PipelinedCollector:
    """Batches of `settings.frames_per_batch` frames on `env`'s device, `total_frames` in all.

    `settings.workers=0`: a `Collector` stepping `env` in this process, between updates. Otherwise a
    `PipelinedCollector` whose processes each build their own copy of `env` (`make_env`: same scenario and
    size, worker i seeds its worlds `seed + i`, compiled if `settings.compile_sim`, one torch thread) and collect
    while this process updates, so collection and learning use separate cores; `env` then only gave the specs.
    Batch k + 2 comes from the weights after the updates on batch k: call `collector.update_policy_weights_()`
    after each round of updates. `state`: a `PipelinedCollector.state_dict()` to carry on from."""
    if not settings.workers:
        return Collector(
            env,
            policy,
            frames_per_batch=settings.frames_per_batch,
            total_frames=total_frames,
            device=env.device,
            auto_register_policy_transforms=False,
            split_trajs=False,
            trust_policy=True,
        )
    factories = env_factories(
        settings.workers,
        env.scenario,
        env.world.num_worlds,
        env.device,
        seed=seed,
        compile_sim=settings.compile_sim,
        guide=guide,
        threads=1,
    )
    return PipelinedCollector(factories, policy, settings.frames_per_batch, total_frames, seed, state)


# ====================================================================
# Update
# --------------------------------------------------------------------
class Minibatch(NamedTuple):
    """One update's transitions as plain tensors (what `DQNLoss` reads from a sample's tensordict)."""

    observation: torch.Tensor
    action: torch.Tensor
    next_observation: torch.Tensor
    reward: torch.Tensor  # (batch, 1)
    terminated: torch.Tensor  # (batch, 1)
    steps: torch.Tensor | None  # (batch,) transitions' lengths; None: one-step
    weight: torch.Tensor | None  # prioritised replay's importance weights; None: uniform
    index: torch.Tensor  # the transitions' slots in the replay memory


def copies(tensors: list[torch.Tensor]) -> list[torch.Tensor]:
    """Detached copies of `tensors`, parameters staying parameters (a compiled graph's guards tell them apart)."""
    return [
        torch.nn.Parameter(t.detach().clone(), t.requires_grad) if isinstance(t, torch.nn.Parameter) else t.clone()
        for t in tensors
    ]


class Learner:
    """One gradient step per minibatch: the update of `update` (DQNLoss's double-DQN targets and loss, backward,
    clipping, the optimizer's step) written as one function of plain tensors, compiled with `compile` into one
    graph; then the lr schedule, the target network's update, the priorities and the weights' average.

    It reads and writes the very tensors of `loss` (the online and target networks) and `optimizer` (Adam's
    `exp_avg`, `exp_avg_sq` and `step`), so their state dicts checkpoint and resume it unchanged."""

    def __init__(
        self,
        network: QNetwork,
        loss: DQNLoss,
        optimizer: torch.optim.Optimizer,
        updater,
        replay: TensorDictReplayBuffer,
        algo: DQNConfig,
        lr_schedule: LambdaLR | None = None,
        average: AveragedModel | None = None,
        compile: bool = True,
    ) -> None:
        self.network, self.optimizer, self.updater, self.algo = network, optimizer, updater, algo
        self.lr_schedule, self.average, self.replay = lr_schedule, average, replay
        self.names = [name for name, _ in network.named_parameters()]
        self.params = [param for _, param in network.named_parameters()]
        online = loss.value_network_params.flatten_keys(".")
        target = loss.target_value_network_params.flatten_keys(".")
        slot = {id(value): key for key, value in online.items()}  # the loss holds the network's own parameters
        self.target = [target[slot[id(param)]] for param in self.params]  # updated in place by `updater`
        self.adam = algo.optimizer is Optimizer.adam
        # Adam's constants, read here: in the graph a read of the optimizer's param group guards on its lr too, which
        # an lr schedule changes at every update (a recompile each time)
        group = optimizer.param_groups[0]
        self.betas, self.eps = (group["betas"], group["eps"]) if self.adam else ((0.0, 0.0), 0.0)
        self.compiled = compile
        self.step_fn = torch.compile(self._step, dynamic=False) if compile else self._step
        self.buffers: dict[str, torch.Tensor] = {}  # minibatch tensors, read into again for each batch

    def minibatches(self) -> Iterator[Minibatch]:
        """The `algo.updates_per_batch` minibatches of one collected batch, as `replay.sample()` would draw them.

        Uniform: all their indices in one draw (the same numbers from the same generator as one `sample()` per
        update), the memory's rows read once with `index_select` into buffers kept across batches (no per-call
        tensordict work, no fresh pages). Prioritised: each drawn after the previous update wrote its priorities."""
        replay, count, size = self.replay, self.algo.updates_per_batch, self.algo.batch_size
        memory = replay.storage[: len(replay)]  # views of the memory's tensors
        if isinstance(replay.sampler, PrioritySampler):
            for _ in range(count):
                index, info = replay.sampler.sample(replay.storage, size)
                yield self._read(memory, index, info["priority_weight"])
            return
        index = torch.randint(0, len(replay), (count * size,), device=replay.storage.device)
        read = self._read(memory, index, None)
        for k in range(count):
            part = slice(k * size, (k + 1) * size)
            yield Minibatch(*(None if tensor is None else tensor[part] for tensor in read))

    def _read(self, memory: TensorDictBase, index: torch.Tensor, weight: torch.Tensor | None) -> Minibatch:
        """The rows `index` of the memory's tensors that an update reads."""
        rows = {}
        for key in ("observation", "action", ("next", "observation"), ("next", "reward"), ("next", "terminated")):
            rows[key] = self._rows(memory[key], index, str(key))
        steps = memory.get("steps_to_next_obs", None)
        steps = None if steps is None else self._rows(steps, index, "steps_to_next_obs")
        obs, action, nxt = rows["observation"], rows["action"], rows["next", "observation"]
        return Minibatch(obs, action, nxt, rows["next", "reward"], rows["next", "terminated"], steps, weight, index)

    def _rows(self, tensor: torch.Tensor, index: torch.Tensor, name: str) -> torch.Tensor:
        buffer = self.buffers.get(name)
        if buffer is None or buffer.shape[0] != index.numel():
            buffer = self.buffers[name] = tensor.new_empty((index.numel(), *tensor.shape[1:]))
        return torch.index_select(tensor, 0, index, out=buffer)

    def compile_ahead(self, env: NavigationEnv, transitions: Callable[[TensorDictBase], TensorDictBase]) -> None:
        """Build the compiled update's graph now, on zero minibatches shaped as `env`'s transitions and on copies
        of the parameters and optimizer state, so that a run compiles it while its collector process compiles the
        worlds, not after. The weights, the optimizer, the memory and every random generator stay as they were;
        eager (`compile=False`): nothing to do."""
        if not self.compiled:
            return
        fake = env.fake_tensordict()  # zeros with the specs' shapes and dtypes, drawn from no generator
        batch = transitions(fake.unsqueeze(-1).expand(*fake.shape, self.algo.n_step + 1).clone())
        index = torch.zeros(self.algo.batch_size, dtype=torch.long)
        minibatch = self._read(batch, index, None)
        if isinstance(self.replay.sampler, PrioritySampler):
            minibatch = minibatch._replace(weight=torch.ones(self.algo.batch_size))
        params, target = copies(self.params), copies(self.target)
        moments = [[], [], []]
        if self.adam:  # Adam's state as `_moments` holds it, without creating it in the optimizer
            keys = ("exp_avg", "exp_avg_sq", "step")
            zero = lambda p: dict(zip(keys, (torch.zeros_like(p), torch.zeros_like(p), torch.tensor(0.0)), strict=True))
            states = [self.optimizer.state.get(p) or zero(p) for p in self.params]
            moments = [[state[key].clone() for state in states] for key in keys]
        lr = torch.tensor(self.optimizer.param_groups[0]["lr"], dtype=torch.float64)
        self.step_fn(params, target, *moments, lr, minibatch)
        self.buffers.clear()  # sized again by the first real read

    def _moments(self) -> tuple[list[torch.Tensor], list[torch.Tensor], list[torch.Tensor]]:
        """Adam's `exp_avg`, `exp_avg_sq` and `step` per parameter, created as `torch.optim.Adam` creates them (its
        state dict then holds them); SGD keeps none."""
        if not self.adam:
            return [], [], []
        for param in self.params:
            state = self.optimizer.state[param]
            if not state:
                state["step"] = torch.tensor(0.0)
                state["exp_avg"] = torch.zeros_like(param, memory_format=torch.preserve_format)
                state["exp_avg_sq"] = torch.zeros_like(param, memory_format=torch.preserve_format)
        states = [self.optimizer.state[param] for param in self.params]
        return [s["exp_avg"] for s in states], [s["exp_avg_sq"] for s in states], [s["step"] for s in states]

    def _loss(self, params, target, batch: Minibatch) -> tuple[torch.Tensor, torch.Tensor]:
        """DQNLoss's loss and squared TD errors: Q(s, a) against r + gamma^k (1 - terminated) Q_target(s', a*)."""
        algo = self.algo
        online = dict(zip(self.names, params, strict=True))
        q = functional_call(self.network, online, (batch.observation,))
        q_taken = q.gather(-1, batch.action.unsqueeze(-1)).squeeze(-1)
        target_net = dict(zip(self.names, target, strict=True))
        next_target = functional_call(self.network, target_net, (batch.next_observation,))
        if algo.double_dqn:  # the online network picks the action, the target network values it
            detached = {name: param.detach() for name, param in online.items()}
            picked = functional_call(self.network, detached, (batch.next_observation,)).argmax(-1, keepdim=True)
            next_value = next_target.gather(-1, picked)
        else:
            next_value = next_target.max(-1, keepdim=True).values
        gamma = torch.tensor(algo.gamma)
        discount = gamma if batch.steps is None else gamma ** batch.steps.view_as(batch.reward)
        target_value = (batch.reward + discount * (~batch.terminated).int() * next_value).squeeze(-1).detach()
        td_error = (q_taken - target_value).pow(2).detach().unsqueeze(-1)
        if algo.loss is Loss.l2:
            per_sample = F.mse_loss(q_taken, target_value, reduction="none")
        else:
            per_sample = F.smooth_l1_loss(q_taken, target_value, reduction="none")
        if batch.weight is None:
            return per_sample.mean(), td_error
        return (per_sample * batch.weight).sum() / batch.weight.sum(), td_error

    @torch.no_grad()
    def _step(self, params, target, exp_avgs, exp_avg_sqs, steps, lr, batch: Minibatch):
        """Gradients (`torch.func`), clipping as `clip_grad_norm_` does, then Adam's or SGD's step in place, as
        `torch.optim`'s single-tensor code computes it (its bias corrections in float64)."""
        grads, (loss_value, td_error) = grad_and_value(self._loss, has_aux=True)(params, target, batch)
        if self.algo.grad_clip is not None:
            total = torch.linalg.vector_norm(torch.stack([torch.linalg.vector_norm(g) for g in grads]))
            scale = torch.clamp(self.algo.grad_clip / (total + 1e-6), max=1.0)
            grads = [g * scale for g in grads]
        if not self.adam:
            for param, grad in zip(params, grads, strict=True):
                param.sub_(lr.float() * grad)
            return loss_value, td_error
        (beta1, beta2), eps = self.betas, self.eps
        for param, grad, exp_avg, exp_avg_sq, step in zip(params, grads, exp_avgs, exp_avg_sqs, steps, strict=True):
            step.add_(1)
            exp_avg.lerp_(grad, 1 - beta1)
            exp_avg_sq.mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
            count = step.double()
            step_size = (lr / (1 - beta1**count)).float()
            correction2_sqrt = ((1 - beta2**count) ** 0.5).float()
            param.sub_(step_size * (exp_avg / (exp_avg_sq.sqrt() / correction2_sqrt + eps)))
        return loss_value, td_error

    def _update_target(self) -> None:
        """`updater.step()`; a hard one as `HardUpdate` counts and copies, without its per-parameter lookups."""
        updater = self.updater
        if not isinstance(updater, HardUpdate):
            updater.step()
        elif updater.counter == updater.value_network_update_interval:
            with torch.no_grad():
                for target, param in zip(self.target, self.params, strict=True):
                    target.copy_(param)
            updater.counter = 0
        else:
            updater.counter += 1

    def step(self, batch: Minibatch) -> torch.Tensor:
        """One update on `batch`; returns its loss (detached)."""
        lr = torch.tensor(self.optimizer.param_groups[0]["lr"], dtype=torch.float64)
        loss_value, td_error = self.step_fn(self.params, self.target, *self._moments(), lr, batch)
        if self.lr_schedule is not None:
            self.optimizer._opt_called = True  # the flag `optimizer.step()` sets, which the schedule checks for
            self.lr_schedule.step()
        self._update_target()
        if isinstance(self.replay.sampler, PrioritySampler):
            self.replay.update_priority(batch.index, td_error.sqrt())
        if self.average is not None:
            self.average.update_parameters(self.network)
        return loss_value


def update(
    loss: DQNLoss,
    optimizer: torch.optim.Optimizer,
    updater,
    sample,
    grad_clip: float | None,
    lr_schedule: LambdaLR | None = None,
) -> torch.Tensor:
    """One gradient step on a replay sample (and one of the lr schedule), then the target network's update;
    returns the detached loss."""
    loss_value = loss(sample)["loss"]
    optimizer.zero_grad(set_to_none=True)
    loss_value.backward()
    if grad_clip is not None:
        torch.nn.utils.clip_grad_norm_(optimizer.param_groups[0]["params"], grad_clip)
    optimizer.step()
    if lr_schedule is not None:
        lr_schedule.step()
    updater.step()
    return loss_value.detach()

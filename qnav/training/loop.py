"""The DQN training loop: the paper's Algorithm 2 on TorchRL parts (`qnav.agents.dqn`'s builders).

Read top to bottom: `build` makes the parts (env, actor and exploration, loss module and target updater,
optimizer, replay memory, learner); `train` resumes them from the run's checkpoint if there is one
(`qnav.training.checkpoint`), then runs one loop that collects a batch, stores it, updates, logs, evaluates and
checkpoints; then saves the brain. Metrics go to the active MLflow run; `qnav.training.run` opens it and evaluates
the brain.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import mlflow
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch.optim.lr_scheduler import LambdaLR
from torch.optim.swa_utils import AveragedModel
from torchrl.data import TensorDictReplayBuffer
from torchrl.objectives import DQNLoss, HardUpdate, SoftUpdate
from tqdm import tqdm

from qnav import tracking
from qnav.agents.brain import save_brain
from qnav.agents.dqn import (
    Learner,
    compiles_update,
    make_actor,
    make_collector,
    make_env,
    make_exploration,
    make_loss,
    make_lr_schedule,
    make_optimizer,
    make_replay,
    make_transitions,
    make_weight_average,
    planned_updates,
)
from qnav.agents.exploration import ScheduledEGreedy
from qnav.agents.networks import QNetwork
from qnav.envs.torchrl_env import NavigationEnv
from qnav.eval import evaluate
from qnav.planning import Mode, PlannerConfig, with_navigator
from qnav.training.checkpoint import Checkpoint, network_record
from qnav.training.config import TrainConfig

EvalHook = Callable[[int, dict], None]  # (frames so far, interim evaluation figures)
log = logging.getLogger("qnav")


@dataclass
class TrainingResult:
    """What a training loop (the DQN's, or the Q-table's) hands on: counts, timing, the learning curve, where the
    brain (or table) was saved and, for a DQN, the greedy network itself."""

    frames: int
    seconds: float
    history: list[dict[str, float]]  # one row per logged batch: frames and the `train.*` metrics
    brain_dir: Path
    frames_per_s: float
    updates: int = 0
    network: QNetwork | None = None


@dataclass
class Parts:
    """What a DQN run is built from (`build`), and what its checkpoint holds."""

    env: NavigationEnv  # with collector processes, only the specs: each worker steps its own worlds
    workers: int  # collector processes (0: the worlds are stepped here, between updates)
    guide: PlannerConfig | None  # planner.mode=waypoint: the planner of the waypoints the worlds steer by; else None
    behaviour: TensorDictModuleBase  # the actor with its exploration: what the collector acts with
    exploration: ScheduledEGreedy
    network: QNetwork  # the online network
    loss_module: DQNLoss  # the online and target networks, the TD loss
    target_updater: HardUpdate | SoftUpdate  # of the target network, from the online one
    optimizer: torch.optim.Optimizer
    lr_schedule: LambdaLR | None
    replay: TensorDictReplayBuffer
    weight_average: AveragedModel | None  # algo.ema_decay > 0: the brain is this average of the weights
    learner: Learner  # one gradient step per minibatch, on the tensors above

    @property
    def brain(self) -> QNetwork:
        """The network the interim evaluations and the saved brain use."""
        return self.network if self.weight_average is None else self.weight_average.module


def build(cfg: TrainConfig) -> Parts:
    """Every part of a DQN run, from its config: TorchRL's builders in `qnav.agents.dqn`, wired."""
    algo, workers = cfg.algo, cfg.collector.workers
    guide = cfg.planner if cfg.planner.mode is Mode.waypoint else None
    trained_on = cfg.shaping.apply(cfg.scenario)  # shaped; the interim evaluations and the brain: cfg.scenario
    device, compile_here = torch.device(cfg.collector.device), cfg.collector.compile_sim and not workers
    env = make_env(trained_on, cfg.collector.num_envs, device, cfg.seed, compile_here, guide)
    actor = make_actor(env, cfg.network)
    behaviour, exploration = make_exploration(actor, env, cfg.epsilon)
    loss_module, target_updater = make_loss(actor, algo)
    optimizer = make_optimizer(loss_module, algo)
    updates = planned_updates(algo, cfg.collector.frames_per_batch)
    lr_schedule = make_lr_schedule(optimizer, algo, updates)
    replay = make_replay(algo, device)
    network = actor.module[0].module  # QValueActor = (TensorDictModule(QNetwork), QValueModule)
    weight_average = make_weight_average(network, algo)
    learner = Learner(
        network,
        loss_module,
        optimizer,
        target_updater,
        replay,
        algo,
        lr_schedule,
        weight_average,
        compiles_update(algo, updates),
    )
    return Parts(
        env=env,
        workers=workers,
        guide=guide,
        behaviour=behaviour,
        exploration=exploration,
        network=network,
        loss_module=loss_module,
        target_updater=target_updater,
        optimizer=optimizer,
        lr_schedule=lr_schedule,
        replay=replay,
        weight_average=weight_average,
        learner=learner,
    )


def train(
    cfg: TrainConfig, out_dir: Path, run_id: str | None = None, on_eval: EvalHook | None = None
) -> TrainingResult:
    """Train for `cfg.algo.total_frames` (resuming from `out_dir`'s checkpoint if any) into the active MLflow run
    `run_id`; the brain is saved in `out_dir / "brain"`.

    Every `cfg.eval.interim_every` frames the greedy net is evaluated briefly (metrics `interim.*`), and
    `on_eval(frames, figures)` is called: a tuner's pruner raises there to stop a hopeless run."""
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    algo, frames_per_batch = cfg.algo, cfg.collector.frames_per_batch
    parts = build(cfg)
    checkpoint = Checkpoint(out_dir, network_record(cfg.network), run_id, cfg.tracking.checkpoint_replay)
    progress = checkpoint.resume(parts, algo.warmup_frames)
    # the steps logged after the checkpoint (or before a kill ahead of it) stand: none is logged twice
    logged_until = tracking.last_step(run_id, "train.frames_per_s") if run_id is not None else -1
    frames_to_go = -(-(algo.total_frames - progress.frames) // frames_per_batch) * frames_per_batch  # whole batches
    if frames_to_go <= 0:
        log.info("nothing left to train: %d of %d frames done", progress.frames, algo.total_frames)
    if parts.workers:  # worker i seeds its worlds seed + i
        log.info("collecting in %d process(es) beside the learner", parts.workers)
    collector_state, frames_to_collect = checkpoint.collector_state(parts.workers), max(frames_to_go, frames_per_batch)
    collector = make_collector(
        parts.env, parts.behaviour, cfg.collector, frames_to_collect, cfg.seed, parts.guide, collector_state
    )
    transitions = make_transitions(algo)
    checkpoint.resume_collection(parts, collector)
    parts.learner.compile_ahead(parts.env, transitions)  # while the collector process builds its worlds' graphs

    total, shown = progress.frames + max(frames_to_go, 0), cfg.progress
    bar = tqdm(total=total, initial=progress.frames, unit="frame", unit_scale=True, disable=not shown, desc="train")
    next_checkpoint, saved_at = progress.frames + cfg.tracking.checkpoint_every, None
    interim_every = cfg.eval.interim_every
    next_interim = progress.frames + interim_every
    started_at, frames_at_start, first_batch = time.perf_counter(), progress.frames, progress.batches + 1
    rows = tracking.MetricRows(run_id, "train.")  # the learning curve, in batches of rows
    try:  # the collector's processes end with the run, whatever ends it (Ctrl-C included)
        for progress.batches, batch in enumerate(collector if frames_to_go > 0 else [], start=first_batch):
            # collect: a batch of frames_per_batch frames from the behaviour policy, which explores less with each
            frames_in_batch = batch.numel()
            progress.frames += frames_in_batch
            parts.exploration.step(frames_in_batch)

            # store
            parts.replay.extend(transitions(batch))

            # update: updates_per_batch minibatches once the warm-up is filled
            batch_losses = []
            if progress.frames >= progress.learning_starts:
                if algo.prioritized:
                    parts.replay.sampler.beta = algo.beta(progress.frames)
                for minibatch in parts.learner.minibatches():
                    batch_losses.append(parts.learner.step(minibatch))
                    progress.updates += 1
            if parts.workers:  # the collector processes act with the new weights and epsilon
                collector.update_policy_weights_()

            # log
            if progress.batches % cfg.tracking.log_every == 0:
                frames_per_s = (progress.frames - frames_at_start) / (time.perf_counter() - started_at)
                row = batch_row(batch, parts, batch_losses, frames_per_s)
                progress.history.append({"frames": progress.frames, **row})
                if progress.frames > logged_until:
                    rows.add(progress.frames, row)
                bar.set_postfix(bar_postfix(row), refresh=False)
            bar.update(frames_in_batch)

            # evaluate and checkpoint
            if interim_every and progress.frames >= next_interim:
                next_interim += interim_every
                figures = interim_figures(cfg, parts.brain)
                if progress.frames > logged_until:  # asynchronous: with the store away, training goes on
                    interim = {f"interim.{k}": v for k, v in figures.items() if v == v}
                    mlflow.log_metrics(interim, step=progress.frames, synchronous=False)
                if on_eval is not None:
                    on_eval(progress.frames, figures)
            if progress.frames >= next_checkpoint:
                checkpoint.save(parts, collector, progress)
                next_checkpoint, saved_at = next_checkpoint + cfg.tracking.checkpoint_every, progress.frames
        if saved_at != progress.frames:  # the end's checkpoint, unless the last batch wrote it
            checkpoint.save(parts, collector, progress)
    finally:
        bar.close()
        collector.shutdown()
        rows.flush()
    elapsed = time.perf_counter() - started_at
    if run_id is not None:  # what a store that went away missed (its retries spent) is logged now, from the history
        tracking.catch_up(run_id, progress.history, "train.")
    log.info("trained %d frames, %d updates in %.0f s", progress.frames, progress.updates, elapsed)

    extra = {"frames": progress.frames, "mlflow_run_id": run_id, "planner": str(cfg.planner.mode)}
    brain_dir = save_brain(out_dir / "brain", parts.brain, cfg.scenario, extra)
    return TrainingResult(
        frames=progress.frames,
        seconds=elapsed,
        history=progress.history,
        brain_dir=brain_dir,
        frames_per_s=(progress.frames - frames_at_start) / max(elapsed, 1e-9),
        updates=progress.updates,
        network=parts.brain,
    )


def bar_postfix(row: dict[str, float]) -> dict[str, str]:
    """What the progress bar shows of a batch's log row: reward per step, targets and contacts per 1k, epsilon."""
    return {
        "r": f"{row['reward_per_step']:+.4f}",
        "tgt": f"{row['targets_per_1k']:.1f}",
        "cnt": f"{row['contacts_per_1k']:.1f}",
        "eps": f"{row['epsilon']:.2f}",
    }


def batch_row(batch: TensorDictBase, parts: Parts, losses: list[torch.Tensor], frames_per_s: float) -> dict:
    """One row of the learning curve (metrics `train.*`): what the behaviour policy met in this batch, what the
    network thought of it, exploration's epsilon, the batch's mean loss and the learning rate."""
    frames = batch.numel()
    row = {
        "reward_per_step": batch["next", "reward"].mean().item(),
        "targets_per_1k": 1000.0 * batch["next", "caught"].sum().item() / frames,
        "contacts_per_1k": 1000.0 * batch["next", "contacts"].sum().item() / frames,
        "q_mean": batch["chosen_action_value"].mean().item(),
        "epsilon": parts.exploration.eps.item(),
        "frames_per_s": frames_per_s,
    }
    if losses:
        row["loss"] = torch.stack(losses).mean().item()
    if parts.lr_schedule is not None:
        row["lr"] = parts.optimizer.param_groups[0]["lr"]
    return row


def interim_figures(cfg: TrainConfig, network: QNetwork) -> dict[str, float]:
    """A quick look at the greedy network from the reset (`interim.*`, what a tuner's pruner judges), not the
    steady state; on the unshaped scenario, the first evaluation seed."""
    ev = cfg.eval
    act, navigator = with_navigator(cfg.planner, lambda obs: network(obs).argmax(-1))
    return evaluate(
        cfg.scenario,
        act,
        ev.interim_envs,
        ev.interim_steps,
        tuple(ev.seeds[:1]),
        cfg.collector.device,
        guide=navigator,
        steady_state=False,
    ).figures

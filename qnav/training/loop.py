"""The DQN training loop: the paper's Algorithm 2 on TorchRL parts (`qnav.agents.dqn`'s builders).

Read top to bottom: build (env, actor, exploration, loss, optimizer, replay, collector), resume from a
checkpoint if there is one, then one loop that collects a batch, stores it, updates, logs and checkpoints;
then save the brain. Metrics go to the active MLflow run; `qnav.training.run` opens it and evaluates the brain.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import mlflow
import torch
from tensordict import TensorDict
from torchrl.objectives import HardUpdate
from tqdm import tqdm

from qnav import tracking
from qnav.agents.brain import save_brain
from qnav.agents.dqn import (
    Learner,
    compiles_update,
    load_replay_state,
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
    replay_state,
)
from qnav.agents.networks import QNetwork
from qnav.eval import evaluate
from qnav.planning import Mode, with_navigator
from qnav.training.checkpoint import (
    CHECKPOINT,
    CheckpointError,
    first_line,
    latest_checkpoint,
    network_record,
    save_checkpoint,
)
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


def interim_figures(cfg: TrainConfig, network: QNetwork) -> dict[str, float]:
    """A quick look at the greedy network from the reset (`interim.*`, what a tuner's pruner judges), not the
    steady state; on the unshaped scenario, the first evaluation seed."""
    ev = cfg.eval
    act, navigator = with_navigator(cfg.planner, lambda obs: network(obs).argmax(-1))
    seeds = tuple(ev.seeds[:1])
    return evaluate(
        cfg.scenario,
        act,
        ev.interim_envs,
        ev.interim_steps,
        seeds,
        cfg.collector.device,
        guide=navigator,
        steady_state=False,
    ).figures


def train(
    cfg: TrainConfig, out_dir: Path, run_id: str | None = None, on_eval: EvalHook | None = None
) -> TrainingResult:
    """Train for `cfg.algo.total_frames` (resuming from `out_dir`'s checkpoint if any) into the active MLflow run
    `run_id`; the brain is saved in `out_dir / "brain"`.

    Every `cfg.eval.interim_every` frames the greedy net is evaluated briefly (metrics `interim.*`), and
    `on_eval(frames, figures)` is called: a tuner's pruner raises there to stop a hopeless run."""
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    algo, device = cfg.algo, torch.device(cfg.collector.device)
    workers = cfg.collector.workers
    planner = cfg.planner
    waypoints = (
        (planner.resolution, planner.lookahead, planner.map_obstacles, planner.map_margin)
        if planner.mode is Mode.waypoint
        else None
    )
    trained_on = cfg.shaping.apply(cfg.scenario)  # shaped; the interim evaluations and the brain: cfg.scenario
    # with collector processes this env only gives the specs: each worker steps its own
    env = make_env(
        trained_on, cfg.collector.num_envs, device, cfg.seed, cfg.collector.compile_sim and not workers, waypoints
    )
    actor = make_actor(env, cfg.network)
    policy, egreedy = make_exploration(actor, env, cfg.epsilon)
    loss, updater = make_loss(actor, algo)
    optimizer = make_optimizer(loss, algo)
    planned = planned_updates(algo, cfg.collector.frames_per_batch)
    lr_schedule = make_lr_schedule(optimizer, algo, planned)
    replay = make_replay(algo, device)
    network = actor.module[0].module  # QValueActor = (TensorDictModule(QNetwork), QValueModule)
    average = make_weight_average(network, algo)
    brain = network if average is None else average.module  # what the interim evaluations and the brain use
    compiled = compiles_update(algo, planned)
    learner = Learner(network, loss, optimizer, updater, replay, algo, lr_schedule, average, compiled)

    frames, updates, batches, history, logged_until = 0, 0, 0, [], -1
    warmup_until = algo.warmup_frames
    found = latest_checkpoint(out_dir)
    state, checkpoint_path = found if found is not None else (None, out_dir / CHECKPOINT)
    if state is not None:  # resume: networks, optimizer (and lr), exploration, counters, replay (worlds: below)
        try:
            loss.load_state_dict(state["loss"])
            optimizer.load_state_dict(state["optimizer"])
        except (RuntimeError, KeyError, ValueError) as error:  # tensors of other shapes, or other parameter groups
            mismatch = first_line(error)
            raise CheckpointError(f"{checkpoint_path}: does not fit this run's networks ({mismatch})") from None
        if lr_schedule is not None and "lr_schedule" in state:
            lr_schedule.load_state_dict(state["lr_schedule"])
        egreedy.load_state_dict(state["egreedy"])
        if "target_counter" in state:
            updater.counter = state["target_counter"]
        if average is not None and "weight_average" in state:
            average.load_state_dict(state["weight_average"])
        frames, updates = state["frames"], state["updates"]
        batches, history = state.get("batches", 0), state.get("history", [])
        if "replay" in state:
            load_replay_state(replay, state["replay"])
        else:
            warmup_until = frames + algo.warmup_frames
            log.info("the checkpoint holds no replay memory: it refills, and the run differs from an uninterrupted one")
    if run_id is not None:  # the steps logged after the checkpoint (or before a kill ahead of it) stand: none twice
        logged_until = tracking.last_step(run_id, "train.frames_per_s")

    fpb = cfg.collector.frames_per_batch
    remaining = -(-(algo.total_frames - frames) // fpb) * fpb  # whole collector batches
    if remaining <= 0:
        log.info("nothing left to train: %d of %d frames done", frames, algo.total_frames)
    if workers:  # worker i seeds its worlds seed + i
        log.info("collecting in %d process(es) beside the learner", workers)
    carried = state.get("collector") if state is not None and workers else None  # the processes' worlds and batches
    collector = make_collector(env, policy, cfg.collector, max(remaining, fpb), cfg.seed, waypoints, carried)
    transitions = make_transitions(algo)
    if state is not None:  # after the collector, whose start reset the worlds and may have drawn random numbers
        if workers and carried is None:
            log.info("the checkpoint holds no collector processes' state: the run differs from an uninterrupted one")
        elif not workers and "world" in state:  # the worlds and the collector's carried step (no public setter)
            env.world.restore(state["world"])
            collector._carrier.update(TensorDict.from_dict(state["carrier"], batch_size=env.batch_size))
        torch.set_rng_state(state["torch_rng"])
        log.info("resumed from %s at %d frames", checkpoint_path, frames)

    def checkpoint() -> None:
        """Everything an uninterrupted run would carry on with, bit for bit (the collector's worlds included)."""
        saved = {
            "loss": loss.state_dict(),
            "optimizer": optimizer.state_dict(),
            "egreedy": egreedy.state_dict(),
            "frames": frames,
            "updates": updates,
            "batches": batches,
            "history": history,
            "torch_rng": torch.get_rng_state(),
            "mlflow_run_id": run_id,
        }
        if isinstance(updater, HardUpdate):
            saved["target_counter"] = updater.counter
        if lr_schedule is not None:
            saved["lr_schedule"] = lr_schedule.state_dict()
        if average is not None:
            saved["weight_average"] = average.state_dict()
        if cfg.tracking.checkpoint_replay:
            saved["replay"] = replay_state(replay)
        if workers:
            saved["collector"] = collector.state_dict()
        else:
            saved |= {"world": env.world.snapshot(), "carrier": collector._carrier.to_dict()}
        save_checkpoint(out_dir, saved, network_record(cfg.network))

    bar = tqdm(
        total=frames + max(remaining, 0),
        initial=frames,
        unit="frame",
        unit_scale=True,
        disable=not cfg.progress,
        desc="train",
    )
    next_checkpoint = frames + cfg.tracking.checkpoint_every
    interim_every = cfg.eval.interim_every
    next_interim = frames + interim_every
    started, start_frames = time.perf_counter(), frames
    first = batches + 1  # batches counts on over a resume
    try:  # the collector's processes end with the run, whatever ends it (Ctrl-C included)
        for batches, batch in enumerate(collector if remaining > 0 else [], start=first):
            n = batch.numel()
            frames += n
            egreedy.step(n)
            replay.extend(transitions(batch))

            losses = []
            if frames >= warmup_until:
                if algo.prioritized:
                    replay.sampler.beta = algo.beta(frames)
                for minibatch in learner.minibatches():
                    losses.append(learner.step(minibatch))
                    updates += 1
            if workers:  # the collector processes act with the new weights and epsilon
                collector.update_policy_weights_()

            if batches % cfg.tracking.log_every == 0:
                row = {
                    "reward_per_step": batch["next", "reward"].mean().item(),
                    "targets_per_1k": 1000.0 * batch["next", "caught"].sum().item() / n,
                    "contacts_per_1k": 1000.0 * batch["next", "contacts"].sum().item() / n,
                    "q_mean": batch["chosen_action_value"].mean().item(),
                    "epsilon": egreedy.eps.item(),
                    "frames_per_s": (frames - start_frames) / (time.perf_counter() - started),
                }
                if losses:
                    row["loss"] = torch.stack(losses).mean().item()
                if lr_schedule is not None:
                    row["lr"] = optimizer.param_groups[0]["lr"]
                history.append({"frames": frames, **row})
                if frames > logged_until:
                    mlflow.log_metrics({f"train.{k}": v for k, v in row.items()}, step=frames, synchronous=False)
                bar.set_postfix(
                    r=f"{row['reward_per_step']:+.4f}",
                    tgt=f"{row['targets_per_1k']:.1f}",
                    cnt=f"{row['contacts_per_1k']:.1f}",
                    eps=f"{row['epsilon']:.2f}",
                    refresh=False,
                )
            bar.update(n)
            if interim_every and frames >= next_interim:
                next_interim += interim_every
                figures = interim_figures(cfg, brain)
                if frames > logged_until:
                    interim = {f"interim.{k}": v for k, v in figures.items() if v == v}
                    mlflow.log_metrics(interim, step=frames, synchronous=False)  # a store that is away: train on
                if on_eval is not None:
                    on_eval(frames, figures)
            if frames >= next_checkpoint:
                checkpoint()
                next_checkpoint += cfg.tracking.checkpoint_every
        checkpoint()
    finally:
        bar.close()
        collector.shutdown()
    elapsed = time.perf_counter() - started
    if run_id is not None:  # what a store that went away missed (its retries spent) is logged now, from the history
        tracking.catch_up(run_id, history, "train.")
    log.info("trained %d frames, %d updates in %.0f s", frames, updates, elapsed)

    extra = {"frames": frames, "mlflow_run_id": run_id, "planner": str(cfg.planner.mode)}
    brain_dir = save_brain(out_dir / "brain", brain, cfg.scenario, extra)
    return TrainingResult(
        frames=frames,
        seconds=elapsed,
        history=history,
        brain_dir=brain_dir,
        frames_per_s=(frames - start_frames) / max(elapsed, 1e-9),
        updates=updates,
        network=brain,
    )

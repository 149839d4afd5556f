"""`qnav train`: the paper's Algorithm 2 on TorchRL parts, tracked in MLflow, ending with the brain.

Read top to bottom: build (env, actor, exploration, loss, optimizer, replay, collector), then one loop that
collects a batch, stores it, updates, logs and checkpoints, then save the brain and evaluate it.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path

import mlflow
import pandas as pd
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict
from torchrl.objectives import HardUpdate
from tqdm import tqdm

import qnav
from qnav import tracking
from qnav.agents.brain import annotate_brain, save_brain
from qnav.agents.dqn import (
    env_factories,
    load_replay_state,
    make_actor,
    make_collector,
    make_env,
    make_exploration,
    make_loss,
    make_optimizer,
    make_replay,
    make_transitions,
    replay_state,
    update,
)
from qnav.baselines.tabular import train_tabular
from qnav.cli.app import hydra_app, log, run_dir
from qnav.cli.evaluate import log_evaluation, with_planner
from qnav.cli.schema import TrainConfig
from qnav.cli.sweep import open_experiment
from qnav.eval import evaluate, random_policy
from qnav.eval.plots import learning_curves
from qnav.planning import Mode, PlannerConfig
from qnav.sim import make_scenario
from qnav.sim.config import Task
from qnav.tracking.sweeps import job_name

CHECKPOINT = "checkpoint.pt"
EvalHook = Callable[[int, dict], None]  # (frames so far, interim evaluation figures)


def run_name(cfg: TrainConfig) -> str:
    model = cfg.algo.name if cfg.algo.kind == "tabular_q" else cfg.network.name
    return cfg.tracking.run_name or f"{cfg.scenario.name}-{model}-{cfg.epsilon.name}-s{cfg.seed}"


def save_checkpoint(path: Path, state: dict) -> None:
    """Write then rename: a checkpoint is never left half-written, whatever kills the process."""
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)


def train(cfg: TrainConfig, out_dir: Path, run_id: str | None = None, on_eval: EvalHook | None = None) -> dict:
    """Train for `cfg.algo.total_frames` (resuming from `out_dir`'s checkpoint if any); return figures and the net.

    Every `cfg.eval.interim_every` frames the greedy net is evaluated briefly (metrics `interim.*`), and
    `on_eval(frames, figures)` is called: a tuner's pruner raises there to stop a hopeless run."""
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    algo, device = cfg.algo, torch.device(cfg.collector.device)
    workers = cfg.collector.workers
    waypoints = (cfg.planner.resolution, cfg.planner.lookahead) if cfg.planner.mode is Mode.waypoint else None
    env_args = (cfg.shaping.apply(cfg.scenario), cfg.collector.num_envs, device)  # interim evaluation: unshaped
    # with collector processes this env only gives the specs: each worker steps its own
    env = make_env(*env_args, cfg.seed, cfg.collector.compile_sim and not workers, waypoints)
    actor = make_actor(env, cfg.network)
    policy, egreedy = make_exploration(actor, env, cfg.epsilon)
    loss, updater = make_loss(actor, algo)
    optimizer = make_optimizer(loss, algo)
    replay = make_replay(algo, device)

    frames, updates, batches, history, logged_until = 0, 0, 0, [], -1
    warmup_until = algo.warmup_frames
    checkpoint_path = out_dir / CHECKPOINT
    state = torch.load(checkpoint_path, weights_only=True) if checkpoint_path.exists() else None
    if state is not None:  # resume: networks, optimizer, exploration, counters, replay memory (worlds: below)
        loss.load_state_dict(state["loss"])
        optimizer.load_state_dict(state["optimizer"])
        egreedy.load_state_dict(state["egreedy"])
        if "target_counter" in state:
            updater.counter = state["target_counter"]
        frames, updates = state["frames"], state["updates"]
        batches, history = state.get("batches", 0), state.get("history", [])
        if "replay" in state:
            load_replay_state(replay, state["replay"])
        else:
            warmup_until = frames + algo.warmup_frames
            log.info("the checkpoint holds no replay memory: it refills, and the run differs from an uninterrupted one")
        if run_id is not None:  # the steps logged after that checkpoint stand: none is logged twice
            logged_until = tracking.last_step(run_id, "train.frames_per_s")

    fpb = cfg.collector.frames_per_batch
    remaining = -(-(algo.total_frames - frames) // fpb) * fpb  # whole collector batches
    if remaining <= 0:
        log.info("nothing left to train: %d of %d frames done", frames, algo.total_frames)
    source = env  # or one env factory per collector process; worker i seeds its worlds seed + i (afresh on resume)
    if workers:
        log.info("collecting in %d process(es) beside the learner", workers)
        compile_sim = cfg.collector.compile_sim
        source = env_factories(
            workers, *env_args, seed=cfg.seed, compile_sim=compile_sim, waypoints=waypoints, threads=1
        )
    collector = make_collector(source, policy, fpb, max(remaining, fpb), device)
    transitions = make_transitions(algo)
    if state is not None:  # after the collector, whose start reset the worlds and may have drawn random numbers
        if workers:
            log.info("collector processes start their worlds afresh: the run differs from an uninterrupted one")
        elif "world" in state:  # the worlds and the collector's carried step (TorchRL has no public setter)
            env.world.restore(state["world"])
            collector._carrier.update(TensorDict.from_dict(state["carrier"], batch_size=env.batch_size))
        torch.set_rng_state(state["torch_rng"])
        log.info("resumed from %s at %d frames", checkpoint_path, frames)

    def checkpoint() -> None:
        """Everything an uninterrupted run would carry on with (one collector in this process: bit for bit)."""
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
        if cfg.tracking.checkpoint_replay:
            saved["replay"] = replay_state(replay)
        if not workers:
            saved |= {"world": env.world.snapshot(), "carrier": collector._carrier.to_dict()}
        save_checkpoint(checkpoint_path, saved)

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
    network = actor.module[0].module  # QValueActor = (TensorDictModule(QNetwork), QValueModule)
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
                for _ in range(algo.updates_per_batch):
                    losses.append(update(loss, optimizer, updater, replay.sample(), algo.grad_clip))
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
                ev = cfg.eval
                act, navigator = with_planner(cfg.planner, lambda obs: network(obs).argmax(-1), None)
                figures = evaluate(  # a quick look from the reset (`interim.*`), not the steady state
                    cfg.scenario,
                    act,
                    ev.interim_envs,
                    ev.interim_steps,
                    tuple(ev.seeds[:1]),
                    cfg.collector.device,
                    guide=navigator,
                    steady_state=False,
                ).figures
                if frames > logged_until:
                    mlflow.log_metrics({f"interim.{k}": v for k, v in figures.items() if v == v}, step=frames)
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
    log.info("trained %d frames, %d updates in %.0f s", frames, updates, elapsed)

    extra = {"frames": frames, "mlflow_run_id": run_id, "planner": str(cfg.planner.mode)}
    brain_dir = save_brain(out_dir / "brain", network, cfg.scenario, extra)
    return {
        "frames": frames,
        "updates": updates,
        "seconds": elapsed,
        "history": history,
        "brain_dir": brain_dir,
        "network": network,
        "frames_per_s": (frames - start_frames) / max(elapsed, 1e-9),
    }


def resolve_resume(resume: str) -> Path:
    """The run dir of `resume`: a directory holding a checkpoint, or an MLflow run id tagged with one."""
    path = Path(resume)
    if (path / CHECKPOINT).exists():
        return path
    try:
        run = mlflow.get_run(resume)
    except mlflow.exceptions.MlflowException:
        raise SystemExit(
            f"qnav: resume={resume!r} is neither a run dir with {CHECKPOINT} nor a known MLflow run id"
        ) from None
    path = Path(run.data.tags.get("qnav.run_dir", ""))
    if not (path / CHECKPOINT).exists():
        raise SystemExit(f"qnav: run {resume} has no checkpoint at {path / CHECKPOINT}")
    return path


@hydra_app("train")
def main(cfg: TrainConfig) -> None:
    experiment_id, sweep_tags = open_experiment(cfg.tracking, cfg.scenario.name)
    out_dir, run_id = run_dir(), None
    if cfg.resume:
        out_dir = resolve_resume(cfg.resume)
        saved = OmegaConf.load(out_dir / "config.yaml")
        cfg = OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(TrainConfig), saved))
        run_id = torch.load(out_dir / CHECKPOINT, weights_only=True)["mlflow_run_id"]
        experiment_id = mlflow.get_run(run_id).info.experiment_id
    run_training(cfg, out_dir, experiment_id, sweep_tags, run_id)


def run_training(
    cfg: TrainConfig,
    out_dir: Path,
    experiment_id: str,
    extra_tags: dict[str, str] | None = None,
    run_id: str | None = None,
    on_eval: EvalHook | None = None,
) -> dict:
    """One training run in MLflow (a new one, or `run_id` resumed): train, save, evaluate; returns the brain's
    final figures (`figures`) and the run id (`run_id`). `on_eval` sees each interim evaluation."""
    out_dir.mkdir(parents=True, exist_ok=True)
    if run_id is None:
        OmegaConf.save(OmegaConf.structured(cfg), out_dir / "config.yaml")
    extra_tags = extra_tags or {}
    commit = tracking.git_commit()  # the code this run started with (HEAD may move while it trains)
    tags = {
        "qnav.scenario": cfg.scenario.name,
        "qnav.network": cfg.network.name if cfg.algo.kind == "dqn" else cfg.algo.kind,
        "qnav.epsilon": cfg.epsilon.name,
        "qnav.version": qnav.__version__,
        "mlflow.source.git.commit": commit,
        "qnav.run_dir": str(out_dir.resolve()),
        "qnav.command": "train",
        **extra_tags,
    }
    with tracking.tracked_run(
        run_id=run_id,
        experiment_id=experiment_id,
        run_name=None if run_id else job_name(run_name(cfg), extra_tags),
        tags=None if run_id else tags,
    ) as run:
        if run_id is None:
            mlflow.log_params(tracking.flatten(OmegaConf.to_container(OmegaConf.structured(cfg), resolve=True)))
            mlflow.log_artifact(str(out_dir / "config.yaml"))
        if cfg.algo.kind == "tabular_q":  # the paper's Algorithm 1, a baseline
            started = time.perf_counter()
            agent, history = train_tabular(
                cfg.shaping.apply(cfg.scenario),
                cfg.epsilon,
                cfg.algo.total_frames,
                cfg.collector.num_envs,
                cfg.algo.alpha,
                cfg.algo.gamma,
                cfg.seed,
                progress=cfg.progress,
                compile_sim=cfg.collector.compile_sim,
            )
            elapsed = time.perf_counter() - started
            folder = agent.save(out_dir / "tabular_q")
            mlflow.log_artifacts(str(folder), artifact_path="tabular_q")
            greedy, policy_name = agent.act, "tabular_q"
            result = {
                "frames": cfg.algo.total_frames,
                "seconds": elapsed,
                "history": history,
                "brain_dir": folder,
                "frames_per_s": cfg.algo.total_frames / elapsed,
            }
        else:
            result = train(cfg, out_dir, run.info.run_id, on_eval)
            mlflow.log_artifacts(str(result["brain_dir"]), artifact_path="brain")  # again with its provenance below
            brain = result["network"].eval()
            greedy, policy_name = (lambda obs: brain(obs).argmax(-1)), "brain"
        if result["history"]:
            picture = learning_curves(result["history"], out_dir / "learning_curves.png", title=run_name(cfg))
            mlflow.log_artifact(str(picture))
            pd.DataFrame(result["history"]).to_csv(out_dir / "learning_curves.csv", index=False)
            mlflow.log_artifact(str(out_dir / "learning_curves.csv"))

        ev = cfg.eval
        seeds, device = tuple(ev.seeds), cfg.collector.device
        # metrics.md's rules hold here too: continuing scenarios at steady state, whole episodes
        window = {"burn_in": ev.burn_in, "min_ticks": ev.min_ticks}
        compile_own = cfg.collector.compile_sim  # eager ticks cost tens of ms: compiled, a run-on is cheap
        figures, evaluated = {}, {}
        for name in ev.scenarios:  # a child run per scenario, with every figure and picture of metrics.md
            scenario = cfg.scenario if name == cfg.scenario.name else make_scenario(name)
            child_dir = out_dir / f"eval_{name}"
            child_dir.mkdir(exist_ok=True)
            planner = cfg.planner if scenario.task is Task.goal else PlannerConfig()
            act, navigator = with_planner(planner, greedy, None)
            evaluation = evaluate(
                scenario,
                act,
                ev.num_envs,
                ev.steps,
                seeds,
                device,
                record=ev.steps,
                frame_every=4,
                guide=navigator,
                compile=cfg.collector.compile_sim,
                progress=f"evaluating on {name}" if cfg.progress else None,
                **window,
            )
            tags = {"qnav.command": "evaluate", "qnav.policy": policy_name, "qnav.scenario": name}
            label = f"eval-{policy_name}-{name}"
            with tracking.tracked_run(run_name=label, nested=True, tags=tags, experiment_id=run.info.experiment_id):
                log_evaluation(evaluation, scenario, policy_name, label, child_dir)
            evaluated[name] = evaluation.figures
            if scenario is cfg.scenario:
                figures[cfg.algo.kind] = evaluation.figures
        if cfg.algo.kind not in figures:
            act, navigator = with_planner(cfg.planner, greedy, None)
            figures[cfg.algo.kind] = evaluate(
                cfg.scenario, act, ev.num_envs, ev.steps, seeds, device, guide=navigator, compile=compile_own, **window
            ).figures
        coin = random_policy(torch.Generator().manual_seed(0))
        shown = "random policy" if cfg.progress else None
        figures["random"] = evaluate(
            cfg.scenario, coin, ev.num_envs, ev.steps, seeds, device, compile=compile_own, progress=shown, **window
        ).figures
        # The brain's figures under metrics.md's own names (as an evaluate run has them), the baseline prefixed
        own = {k: v for k, v in figures[cfg.algo.kind].items() if v == v}
        own |= {f"random.{k}": v for k, v in figures["random"].items() if v == v}
        mlflow.log_metrics(own, step=result["frames"])
        if cfg.algo.kind == "dqn":  # the brain carries where it came from and what it scored
            provenance = {
                "config": OmegaConf.to_container(OmegaConf.structured(cfg), resolve=True),
                "commit": commit,
                "mlflow_run_id": run.info.run_id,
                "trained_on": time.strftime("%Y-%m-%d"),
                "train_seconds": round(result["seconds"], 1),
                "frames": result["frames"],
                "updates": result["updates"],
                "frames_per_s": round(result["frames_per_s"]),
                "figures": evaluated,
            }
            annotate_brain(result["brain_dir"], provenance=provenance)
            mlflow.log_artifacts(str(result["brain_dir"]), artifact_path="brain")
            register_as = f"qnav-{cfg.scenario.name}" if cfg.tracking.register else None
            tracking.log_brain_model(result["brain_dir"], brain.obs_dim, register_as)
        mlflow.log_metric("train.frames_per_s", result["frames_per_s"], step=result["frames"])
        print(
            f"run {run.info.run_id} ({run_name(cfg)}): {result['frames']:,} frames in {result['seconds']:.0f} s "
            f"({result['frames_per_s']:,.0f} frames/s); brain at {result['brain_dir']}"
        )
        shown = ["targets_per_1k", "contacts_per_1k", "reward_per_step"]
        if cfg.scenario.task is Task.goal:
            shown = ["success_rate", "collision_rate", "timeout_rate", "reward_per_step"]
        print(f"| policy | {' | '.join(shown)} |\n|---|" + "---:|" * len(shown))
        for policy, f in figures.items():
            cells = [f"{f.get(k, float('nan')):.4g} ± {f.get(k + '_ci95', float('nan')):.2g}" for k in shown]
            print(f"| {policy} | {' | '.join(cells)} |")
    return {"run_id": run.info.run_id, "figures": figures[cfg.algo.kind], "frames": result["frames"]}

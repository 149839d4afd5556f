"""One training run in MLflow, as `qnav train` and each trial of `qnav tune` start it: tags and params, the
training loop (the DQN's, or the paper's Q-table), the learning curves, the brain's final evaluation on each
listed scenario (a child run each) against a random policy, and the brain's provenance."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import mlflow
import pandas as pd
import torch
from omegaconf import OmegaConf

import qnav
from qnav import tracking
from qnav.agents.brain import annotate_brain
from qnav.agents.config import AlgoKind
from qnav.baselines import Policy, random_policy
from qnav.baselines.tabular import train_tabular
from qnav.cpu import mkl_shim_loaded
from qnav.eval import evaluate
from qnav.eval.plots import learning_curves
from qnav.eval.summary import log_evaluation
from qnav.planning import PlannerConfig, with_navigator
from qnav.sim import make_scenario
from qnav.sim.config import Task
from qnav.tracking.sweeps import job_name
from qnav.training.config import TrainConfig
from qnav.training.loop import EvalHook, TrainingResult, train


@dataclass
class TrainedRun:
    """A finished training run: its MLflow run, the brain's final figures on the training scenario, its frames."""

    run_id: str
    figures: dict[str, float]
    frames: int


def run_name(cfg: TrainConfig) -> str:
    """`tracking.run_name`, else `<scenario>-<network>-<epsilon>-s<seed>` (the table's algo name for tabular_q)."""
    model = cfg.algo.name if cfg.algo.kind is AlgoKind.tabular_q else cfg.network.name
    return cfg.tracking.run_name or f"{cfg.scenario.name}-{model}-{cfg.epsilon.name}-s{cfg.seed}"


def train_table(cfg: TrainConfig, out_dir: Path) -> tuple[TrainingResult, Policy]:
    """The paper's Algorithm 1 (a baseline): the Q-table trained and saved in `out_dir / "tabular_q"`; the
    result and the greedy policy."""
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
    result = TrainingResult(cfg.algo.total_frames, elapsed, history, folder, cfg.algo.total_frames / elapsed)
    return result, agent.act


def final_evaluation(
    cfg: TrainConfig, greedy: Policy, policy_name: str, out_dir: Path, experiment_id: str
) -> tuple[dict[str, dict[str, float]], dict[str, dict[str, float]]]:
    """The greedy policy on each of `cfg.eval.scenarios` (a child run each, with every figure and picture of
    metrics.md), then on the training scenario if it was not among them, and a random policy there. The other
    goal presets get the training scenario's planner and goal inputs.

    Returns ({algo kind: the policy's figures, "random": the random policy's}, {scenario: figures})."""
    ev = cfg.eval
    seeds, device = tuple(ev.seeds), cfg.collector.device
    # metrics.md's rules hold here too: continuing scenarios at steady state, whole episodes
    window = {"burn_in": ev.burn_in, "min_ticks": ev.min_ticks}
    compile_own = cfg.collector.compile_sim  # eager ticks cost tens of ms: compiled, a run-on is cheap
    inputs = {"sensor": {"goal_inputs": True}} if cfg.scenario.sensor.goal_inputs else {}  # the brain's inputs
    figures, evaluated = {}, {}
    for name in ev.scenarios:
        scenario = cfg.scenario if name == cfg.scenario.name else make_scenario(name, **inputs)
        child_dir = out_dir / f"eval_{name}"
        child_dir.mkdir(exist_ok=True)
        planner = cfg.planner if scenario.task is Task.goal else PlannerConfig()
        act, navigator = with_navigator(planner, greedy)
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
        with tracking.tracked_run(run_name=label, nested=True, tags=tags, experiment_id=experiment_id):
            log_evaluation(evaluation, scenario, policy_name, label, child_dir)
        evaluated[name] = evaluation.figures
        if scenario is cfg.scenario:
            figures[cfg.algo.kind] = evaluation.figures
    if cfg.algo.kind not in figures:
        act, navigator = with_navigator(cfg.planner, greedy)
        figures[cfg.algo.kind] = evaluate(
            cfg.scenario, act, ev.num_envs, ev.steps, seeds, device, guide=navigator, compile=compile_own, **window
        ).figures
    coin = random_policy(torch.Generator().manual_seed(0))
    shown = "random policy" if cfg.progress else None
    figures["random"] = evaluate(
        cfg.scenario, coin, ev.num_envs, ev.steps, seeds, device, compile=compile_own, progress=shown, **window
    ).figures
    return figures, evaluated


def run_training(
    cfg: TrainConfig,
    out_dir: Path,
    experiment_id: str,
    extra_tags: dict[str, str] | None = None,
    run_id: str | None = None,
    on_eval: EvalHook | None = None,
) -> TrainedRun:
    """One training run in MLflow (a new one in `experiment_id`, or `run_id` resumed from `out_dir`'s
    checkpoint): train, save, evaluate. `extra_tags` join the new run's tags (a sweep's child tags);
    `on_eval` sees each interim evaluation."""
    out_dir.mkdir(parents=True, exist_ok=True)
    if run_id is None:
        OmegaConf.save(OmegaConf.structured(cfg), out_dir / "config.yaml")
    extra_tags = extra_tags or {}
    code = tracking.code_tags()  # the code this run started with (HEAD may move while it trains)
    tags = {
        "qnav.scenario": cfg.scenario.name,
        "qnav.network": cfg.network.name if cfg.algo.kind is AlgoKind.dqn else str(cfg.algo.kind),
        "qnav.epsilon": cfg.epsilon.name,
        "qnav.version": qnav.__version__,
        **code,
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
        if cfg.algo.kind is AlgoKind.tabular_q:
            result, greedy = train_table(cfg, out_dir)
            mlflow.log_artifacts(str(result.brain_dir), artifact_path="tabular_q")
            policy_name = "tabular_q"
        else:
            result = train(cfg, out_dir, run.info.run_id, on_eval)
            mlflow.log_artifacts(str(result.brain_dir), artifact_path="brain")  # again with its provenance below
            brain = result.network.eval()
            greedy, policy_name = (lambda obs: brain(obs).argmax(-1)), "brain"
        if result.history:
            picture = learning_curves(result.history, out_dir / "learning_curves.png", title=run_name(cfg))
            mlflow.log_artifact(str(picture))
            pd.DataFrame(result.history).to_csv(out_dir / "learning_curves.csv", index=False)
            mlflow.log_artifact(str(out_dir / "learning_curves.csv"))

        figures, evaluated = final_evaluation(cfg, greedy, policy_name, out_dir, run.info.experiment_id)
        # The brain's figures under metrics.md's own names (as an evaluate run has them), the baseline prefixed
        own = {k: v for k, v in figures[cfg.algo.kind].items() if v == v}
        own |= {f"random.{k}": v for k, v in figures["random"].items() if v == v}
        mlflow.log_metrics(own, step=result.frames)
        if cfg.algo.kind is AlgoKind.dqn:  # the brain carries where it came from and what it scored
            provenance = {
                "config": OmegaConf.to_container(OmegaConf.structured(cfg), resolve=True),
                "commit": code["mlflow.source.git.commit"],
                "dirty": code["qnav.git_dirty"] == "true",  # uncommitted changes to tracked files
                "mkl_shim": mkl_shim_loaded(),  # which matrix kernels trained it (qnav/cpu.py)
                "mlflow_run_id": run.info.run_id,
                "trained_on": time.strftime("%Y-%m-%d"),
                "train_seconds": round(result.seconds, 1),
                "frames": result.frames,
                "updates": result.updates,
                "frames_per_s": round(result.frames_per_s),
                "figures": evaluated,
            }
            annotate_brain(result.brain_dir, provenance=provenance)
            mlflow.log_artifacts(str(result.brain_dir), artifact_path="brain")
            register_as = f"qnav-{cfg.scenario.name}" if cfg.tracking.register else None
            tracking.log_brain_model(result.brain_dir, brain.obs_dim, register_as)
        mlflow.log_metric("train.frames_per_s", result.frames_per_s, step=result.frames)
        print(
            f"run {run.info.run_id} ({run_name(cfg)}): {result.frames:,} frames in {result.seconds:.0f} s "
            f"({result.frames_per_s:,.0f} frames/s); brain at {result.brain_dir}"
        )
        shown = ["targets_per_1k", "contacts_per_1k", "reward_per_step"]
        if cfg.scenario.task is Task.goal:
            shown = ["success_rate", "collision_rate", "timeout_rate", "reward_per_step"]
        print(f"| policy | {' | '.join(shown)} |\n|---|" + "---:|" * len(shown))
        for policy, f in figures.items():
            cells = [f"{f.get(k, float('nan')):.4g} ± {f.get(k + '_ci95', float('nan')):.2g}" for k in shown]
            print(f"| {policy} | {' | '.join(cells)} |")
    return TrainedRun(run.info.run_id, figures[cfg.algo.kind], result.frames)

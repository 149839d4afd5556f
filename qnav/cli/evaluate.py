"""`qnav evaluate`: a brain or a baseline on any scenario; metrics.md's figures, tables and pictures in MLflow."""

from __future__ import annotations

import mlflow
import torch
from omegaconf import OmegaConf

import qnav
from qnav import tracking
from qnav.agents.brain import BrainError, load_brain
from qnav.baselines import make_baseline
from qnav.baselines.tabular import TabularQ
from qnav.cli.app import fail, hydra_app, log, multirun_job, run_dir
from qnav.cli.schema import REPORT_SEEDS, EvaluateConfig, PolicyKind, report_seed_range
from qnav.eval import evaluate, random_policy
from qnav.eval.rollout import measurement_window
from qnav.eval.summary import log_evaluation
from qnav.planning import PLANNERS, Mode, with_navigator
from qnav.tracking.sweeps import job_name, open_experiment


def make_policy(cfg: EvaluateConfig):
    """(policy, brain or None) for the config; a brain is checked against the scenario first."""
    if cfg.policy is PolicyKind.tabular_q:
        if not cfg.brain:
            fail("policy=tabular_q needs brain=<folder holding tabular_q.safetensors>")
        try:
            return TabularQ.load(cfg.brain, cfg.scenario).act, None
        except (FileNotFoundError, BrainError) as error:
            fail(str(error))
    if cfg.policy is not PolicyKind.brain:  # a baseline
        return make_baseline(cfg.policy, cfg.scenario, gains=cfg.potential_field), None
    if not cfg.brain:
        fail("policy=brain needs brain=<folder | runs:/<run id>/brain>")
    tracking.point_at_store(cfg.tracking.tracking_uri, cfg.brain)
    try:
        brain = load_brain(cfg.brain, cfg.device)
        brain.check_compatible(cfg.scenario)
    except (FileNotFoundError, BrainError, mlflow.exceptions.MlflowException) as error:
        fail(str(error))
    coin = random_policy(torch.Generator(device=cfg.device).manual_seed(12345))

    def act(obs: torch.Tensor) -> torch.Tensor:
        greedy = brain.act(obs)
        if cfg.explore == 0:
            return greedy
        explore = torch.rand(obs.shape[0], device=obs.device) < cfg.explore
        return torch.where(explore, coin(obs), greedy)

    return act, brain


PLANNER_NAMES = {Mode.follow: "path_follow", Mode.dwa: "astar+dwa", Mode.oracle: "oracle"}


def method_name(policy: PolicyKind, mode: Mode) -> str:
    """How a run names its method: the policy, `+waypoint` / `+arbitration` with a path, or the planner's name."""
    if mode in PLANNER_NAMES:
        return PLANNER_NAMES[mode]
    return str(policy) if mode is Mode.none else f"{policy}+{mode}"


@hydra_app("evaluate")
def main(cfg: EvaluateConfig) -> None:
    torch.set_num_threads(cfg.threads)
    if set(cfg.seeds) & set(REPORT_SEEDS):  # docs/metrics.md: choices are made on development seeds only
        log.warning("seeds %s include report seeds (%s): choose nothing on them", cfg.seeds, report_seed_range())
    mode = cfg.planner.mode
    policy, brain = make_policy(cfg) if mode not in PLANNERS else (None, None)
    policy, navigator = with_navigator(cfg.planner, policy, brain.network if brain is not None else None)
    scenario = cfg.scenario
    trained_by = brain.spec.get("mlflow_run_id") if brain is not None else None
    experiment_id, sweep_tags = open_experiment(cfg.tracking, scenario.name, multirun_job())
    parent = None
    # an evaluation folds under its brain's training run, unless it belongs to a sweep or a named experiment
    if trained_by and not sweep_tags and cfg.tracking.experiment is None:
        try:
            experiment_id, parent = mlflow.get_run(trained_by).info.experiment_id, trained_by
        except mlflow.exceptions.MlflowException:
            trained_by = None
    burn_in, steps = measurement_window(scenario, cfg.num_envs, cfg.steps, len(cfg.seeds), cfg.burn_in, cfg.min_ticks)
    label = method_name(cfg.policy, mode)
    name = job_name(cfg.tracking.run_name or f"eval-{label}-{scenario.name}", sweep_tags)
    tags = {
        "qnav.command": "evaluate",
        "qnav.policy": label,
        "qnav.planner": str(mode),
        "qnav.scenario": scenario.name,
        "qnav.version": qnav.__version__,
        **tracking.code_tags(),
    }
    if cfg.brain:
        tags["qnav.brain"] = cfg.brain
    if trained_by:
        tags["qnav.trained_by"] = trained_by
    if parent:
        tags["mlflow.parentRunId"] = parent
    tags |= sweep_tags
    out_dir = run_dir()
    with tracking.tracked_run(experiment_id=experiment_id, run_name=name, tags=tags) as run:
        mlflow.log_params(tracking.flatten(OmegaConf.to_container(OmegaConf.structured(cfg), resolve=True)))
        log.info(
            "evaluating %s on %s: %d seeds x %d worlds x %d steps (burn-in %d)",
            label,
            scenario.name,
            len(cfg.seeds),
            cfg.num_envs,
            steps,
            burn_in,
        )
        result = evaluate(
            scenario,
            policy,
            cfg.num_envs,
            steps,
            tuple(cfg.seeds),
            cfg.device,
            burn_in,
            cfg.record_steps,
            cfg.gif_every,
            cfg.compile_sim,
            navigator,
            cfg.min_ticks,
            progress=f"{label} on {scenario.name}" if cfg.progress else None,
        )
        table = log_evaluation(result, scenario, label, name, out_dir)
        if mode is Mode.shield:
            mlflow.log_metric("shield_override_rate", navigator.override_rate)
            table += f"\nthe dynamic window overrode {navigator.override_rate:.1%} of the policy's actions"
        print(f"run {run.info.run_id} ({name}), artifacts in {out_dir}\n{table}")

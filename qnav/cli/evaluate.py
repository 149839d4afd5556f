"""`qnav evaluate`: a brain or a baseline on any scenario; metrics.md's figures, tables and pictures in MLflow."""

from __future__ import annotations

from pathlib import Path

import mlflow
import torch
from omegaconf import OmegaConf

import qnav
from qnav import tracking
from qnav.agents.brain import BrainError, load_brain
from qnav.baselines import BASELINES, make_baseline
from qnav.baselines.tabular import TabularQ
from qnav.cli.app import fail, hydra_app, log, run_dir
from qnav.cli.schema import EvaluateConfig
from qnav.cli.sweep import open_experiment
from qnav.eval import evaluate, random_policy
from qnav.eval.plots import episode_pictures
from qnav.eval.rollout import measurement_window
from qnav.planning import Mode, Navigator, PlannerConfig
from qnav.tracking.sweeps import job_name

SUMMARY = (
    "targets_per_1k",
    "contacts_per_1k",
    "reward_per_step",
    "safety_rate",
    "collision_index_mean",
    "collision_index_p95",
    "collision_index_max",
    "collision_index_violation_rate",
    "min_clearance",
    "episode_return",
    "episodes_without_contact",
)


def make_policy(cfg: EvaluateConfig):
    """(policy, brain or None) for the config; a brain is checked against the scenario first."""
    if cfg.policy == "tabular_q":
        if not cfg.brain:
            fail("policy=tabular_q needs brain=<folder holding tabular_q.safetensors>")
        try:
            return TabularQ.load(cfg.brain, cfg.scenario).act, None
        except (FileNotFoundError, BrainError) as error:
            fail(str(error))
    if cfg.policy != "brain":
        if cfg.policy not in BASELINES:
            fail(f"policy: unknown policy {cfg.policy!r} (choose from brain, tabular_q, {', '.join(BASELINES)})")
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


def summary_table(figures: dict[str, float]) -> str:
    """Markdown: each summary figure, its 95% t interval over evaluation seeds and n (extremes: no interval)."""
    lines = ["| figure | value | 95% CI (±) | n |", "|---|---:|---:|---:|"]
    for key in SUMMARY:
        if key in figures:
            interval = figures.get(f"{key}_ci95")
            shown = "extreme" if interval is None else f"{interval:.2g}"
            lines.append(f"| {key} | {figures[key]:.4g} | {shown} | {figures.get(f'{key}_n', 0):.0f} |")
    return "\n".join(lines)


def log_evaluation(result, scenario, policy: str, name: str, out_dir: Path) -> str:
    """Figures, tables and pictures of an evaluation into `out_dir` and the active MLflow run; the summary."""
    mlflow.log_metrics({k: v for k, v in result.figures.items() if v == v})
    result.steps.to_parquet(out_dir / "steps.parquet")
    result.episodes.to_csv(out_dir / "episodes.csv", index=False)
    result.seed_table().to_csv(out_dir / "seeds.csv", index=False)
    table = summary_table(result.figures)
    window = f"burn-in {result.figures['burn_in']:.0f} ticks, {result.figures['robot_ticks']:,.0f} robot-ticks"
    (out_dir / "summary.md").write_text(f"# {name}\n\n{window}; ± is a 95% t interval over seeds\n\n{table}\n")
    files = [out_dir / f for f in ("steps.parquet", "episodes.csv", "seeds.csv", "summary.md")]
    files += episode_pictures(result.recording, scenario, f"{policy} on {scenario.name}", out_dir)
    for path in files:
        mlflow.log_artifact(str(path))
    return table


def with_planner(cfg: PlannerConfig, policy, brain) -> tuple:
    """(policy, navigator or None): the local policy combined with the global path as `planner.mode` says."""
    if cfg.mode is Mode.none:
        return policy, None
    q_values = brain.network if brain is not None else None
    navigator = Navigator.from_config(cfg, policy, q_values)
    return navigator.act, navigator


def method_name(policy: str, mode: Mode) -> str:
    """How a run names its method: the policy, `+waypoint` / `+arbitration` with a planner, or path_follow."""
    if mode is Mode.follow:
        return "path_follow"
    return policy if mode is Mode.none else f"{policy}+{mode}"


@hydra_app("evaluate")
def main(cfg: EvaluateConfig) -> None:
    torch.set_num_threads(cfg.threads)
    mode = cfg.planner.mode
    policy, brain = make_policy(cfg) if mode is not Mode.follow else (None, None)
    policy, navigator = with_planner(cfg.planner, policy, brain)
    scenario = cfg.scenario
    trained_by = brain.spec.get("mlflow_run_id") if brain is not None else None
    experiment_id, sweep_tags = open_experiment(cfg.tracking, scenario.name)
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
        "mlflow.source.git.commit": tracking.git_commit(),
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
        print(f"run {run.info.run_id} ({name}), artifacts in {out_dir}\n{table}")

"""`qnav tune`: an Optuna study over a search space from `sweeps/tune/`, each trial a `qnav train` run.

Optuna is driven directly (the Hydra Optuna sweeper pins optuna<3). The study is stored in SQLite under
outputs/ and resumed by name; the MLflow side is a sweep: one parent run per study, a child run per trial (its
sampled overrides as `qnav.job_overrides`, its objective as the metric `objective`). A trial reports each interim
evaluation (`interim_every` frames) to the median pruner, which stops trials that trail the study's median.
"""

from __future__ import annotations

import warnings

import mlflow
import optuna
import pandas as pd
from hydra import compose
from mlflow import MlflowClient
from omegaconf import OmegaConf

from qnav import tracking
from qnav.cli.app import hydra_app, log, run_dir
from qnav.cli.schema import ParamRange, TrainConfig, TuneConfig
from qnav.eval.plots import study_history
from qnav.tracking import experiment_name
from qnav.tracking.sweeps import Sweep, finish_parent, start_parent
from qnav.training.run import run_training

PARENT_ATTR = "mlflow_parent_run_id"
warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)  # heartbeats


def suggest(trial: optuna.Trial, name: str, space: ParamRange):
    if space.type == "categorical":
        return trial.suggest_categorical(name, list(space.choices))
    if space.type == "int":
        return trial.suggest_int(name, int(space.low), int(space.high), step=int(space.step or 1), log=space.log)
    return trial.suggest_float(name, space.low, space.high, step=space.step, log=space.log)


def trial_config(cfg: TuneConfig, sampled: dict) -> tuple[TrainConfig, list[str]]:
    """The `qnav train` config of one trial: the space's fixed overrides, the command's, then the sampled ones."""
    seeds = ",".join(str(s) for s in cfg.eval_seeds)  # scored on seeds no report uses (metrics.md)
    overrides = [*cfg.space.overrides, *cfg.train, f"eval.interim_every={cfg.interim_every}", f"eval.seeds=[{seeds}]"]
    overrides += [f"{key}={value}" for key, value in sampled.items()]
    return OmegaConf.to_object(compose("train", overrides=overrides)), overrides


def storage_url(cfg: TuneConfig) -> str:
    if cfg.storage:
        return cfg.storage
    tracking.OUTPUTS.mkdir(exist_ok=True)
    return f"sqlite:///{(tracking.OUTPUTS / 'optuna.db').resolve()}"


def make_study(cfg: TuneConfig) -> optuna.Study:
    # Heartbeats let a rerun fail (and retry once) a trial whose process died.
    storage = optuna.storages.RDBStorage(
        storage_url(cfg),
        heartbeat_interval=60,
        grace_period=180,
        heartbeat_stale_trial_callback=optuna.storages.RetryHeartbeatStaleTrialCallback(max_retry=1),
    )
    pruner = (
        optuna.pruners.MedianPruner(cfg.pruner.n_startup_trials, cfg.pruner.n_warmup_steps)
        if cfg.pruner.kind == "median"
        else optuna.pruners.NopPruner()
    )
    study = optuna.create_study(
        study_name=cfg.space.study,
        storage=storage,
        direction=str(cfg.space.direction),
        pruner=pruner,
        load_if_exists=True,
    )
    # Seeded, but not the same stream again when a rerun resumes the study
    study.sampler = optuna.samplers.TPESampler(seed=cfg.seed + len(study.trials))
    return study


def open_parent(cfg: TuneConfig, study: optuna.Study, uri: str, experiment_id: str) -> Sweep:
    """The study's MLflow parent run: the one a previous `qnav tune` of this study made, or a new one."""
    swept = tuple(cfg.space.params)
    client = MlflowClient(uri)
    run_id = study.user_attrs.get(PARENT_ATTR)
    if run_id:
        try:
            run = client.get_run(run_id)
            client.update_run(run_id, status="RUNNING")
            return Sweep(run.data.tags["qnav.sweep_id"], run_id, run.info.experiment_id, uri, swept)
        except mlflow.exceptions.MlflowException:
            log.info("the study's parent run %s is not in %s: starting a new one", run_id, uri)
    params = {f"space.{k}": OmegaConf.to_yaml(OmegaConf.structured(v)).strip() for k, v in cfg.space.params.items()}
    params |= {"objective": str(cfg.space.objective), "overrides": " ".join([*cfg.space.overrides, *cfg.train])}
    tags = {"qnav.sweep_command": "tune", "qnav.study": cfg.space.study}
    sweep = start_parent(uri, experiment_id, f"tune-{cfg.space.study}", f"tune-{cfg.space.study}", params, tags, swept)
    study.set_user_attr(PARENT_ATTR, sweep.parent_run_id)
    return sweep


def trials_frame(study: optuna.Study) -> pd.DataFrame:
    """Number, state and objective of each trial (a pruned one: its last interim value)."""
    rows = []
    for t in study.trials:
        value = t.value if t.value is not None else (list(t.intermediate_values.values()) or [None])[-1]
        rows.append({"number": t.number, "state": t.state.name, "value": value, **t.params})
    names = sorted({k for t in study.trials for k in t.params})
    return pd.DataFrame(rows, columns=["number", "state", "value", *names])


@hydra_app("tune")
def main(cfg: TuneConfig) -> None:
    space, out_dir = cfg.space, run_dir()
    base, _ = trial_config(cfg, {})  # the fixed overrides are checked before anything is created
    for name, value_range in space.params.items():  # and each dimension at its bounds or choices
        for value in value_range.choices or [value_range.low, value_range.high]:
            trial_config(cfg, {name: int(value) if value_range.type == "int" else value})
    uri = cfg.tracking.tracking_uri or tracking.default_tracking_uri()
    experiment_id = tracking.setup_experiment(uri, experiment_name(cfg.tracking, base.scenario.name))
    study = make_study(cfg)
    sweep = open_parent(cfg, study, uri, experiment_id)
    finished = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    remaining = cfg.n_trials - len(study.get_trials(deepcopy=False, states=finished))
    print(
        f"qnav: study {space.study} in {storage_url(cfg)}: {cfg.n_trials - remaining} trials done, "
        f"{max(remaining, 0)} to run; MLflow parent run {sweep.parent_run_id}"
    )

    def objective(trial: optuna.Trial) -> float:
        sampled = {name: suggest(trial, name, value_range) for name, value_range in space.params.items()}
        train_cfg, overrides = trial_config(cfg, sampled)
        tags = sweep.child_tags(overrides, trial.number) | {"qnav.trial": str(trial.number)}
        active: list[str] = []

        def on_eval(frames: int, figures: dict) -> None:
            active[:] = [mlflow.active_run().info.run_id]
            trial.report(space.objective.value(figures), step=frames)
            if trial.should_prune():
                raise optuna.TrialPruned(f"trial {trial.number} pruned at {frames:,} frames")

        try:
            trial_dir = out_dir / f"trial_{trial.number}"
            result = run_training(train_cfg, trial_dir, sweep.experiment_id, tags, on_eval=on_eval)
        except optuna.TrialPruned:
            client = MlflowClient(uri)
            for run_id in active:
                client.set_tag(run_id, "qnav.trial_state", "pruned")
                client.set_terminated(run_id, "KILLED")
            raise
        value = space.objective.value(result.figures)
        MlflowClient(uri).log_metric(result.run_id, "objective", value)
        MlflowClient(uri).set_tag(result.run_id, "qnav.trial_state", "complete")
        return value

    failed = True
    try:
        if remaining > 0:
            study.optimize(objective, n_trials=remaining, catch=(), show_progress_bar=True)
        failed = False
    finally:
        frame = trials_frame(study)
        frame.to_csv(out_dir / "trials.csv", index=False)
        picture = study_history(frame, out_dir / "study_history.png", str(space.direction) == "maximize", space.study)
        client = MlflowClient(uri)
        client.log_artifact(sweep.parent_run_id, str(out_dir / "trials.csv"))
        client.log_artifact(sweep.parent_run_id, str(picture))
        shown = ["objective", "targets_per_1k", "contacts_per_1k"]
        finish_parent(sweep, out_dir, "objective", str(space.direction), shown, failed)
    print(frame.to_markdown(index=False, floatfmt=".4g"))
    if any(t.state == optuna.trial.TrialState.COMPLETE for t in study.trials):
        best = study.best_trial
        print(f"best: trial {best.number}, objective {best.value:.4g}, {best.params}")
    print(f"qnav compare sweep={sweep.sweep_id}   # the trials' MLflow runs")

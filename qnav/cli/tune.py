"""`qnav tune`: an Optuna study over a search space from `sweeps/tune/`, each trial a `qnav train` run.

Optuna is driven directly (the Hydra Optuna sweeper pins optuna<3). The study is stored under outputs/ and
resumed by name; the MLflow side is a sweep: one parent run per study, a child run per trial (its sampled
overrides as `qnav.job_overrides`, its objective as the metric `objective`). A trial reports each interim
evaluation (`interim_every` frames) to the median pruner, which stops trials that trail the study's median.

Several workers share one study as the jobs of a multirun, `qnav tune -m worker='range(4)'` with any Hydra
launcher (joblib on this machine, `hydra/launcher=slurm` on a cluster): `StudyCallback` creates the study and
its parent run before they start and sums the study up after, and each worker runs trials until the study
holds `n_trials`. Their storage must take concurrent writers: Optuna's journal file (the default then) or a
database server, not a SQLite file.
"""

from __future__ import annotations

import atexit
import sys
import warnings
from pathlib import Path
from typing import Any

import mlflow
import optuna
import pandas as pd
from hydra import compose
from hydra.core.hydra_config import HydraConfig
from hydra.experimental.callback import Callback
from hydra.types import RunMode
from mlflow import MlflowClient
from omegaconf import DictConfig, OmegaConf

from qnav import tracking
from qnav.cli.app import check_launcher, fail, hydra_app, job_configs, log, mark_started, run_dir
from qnav.cli.schema import ParamKind, ParamRange, TrainConfig, TuneConfig
from qnav.tracking import experiment_name
from qnav.tracking.sweeps import Sweep, finish_parent, start_parent
from qnav.training.run import run_training

PARENT_ATTR = "mlflow_parent_run_id"
warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)  # heartbeats


def suggest(trial: optuna.Trial, name: str, space: ParamRange):
    if space.type is ParamKind.categorical:
        return trial.suggest_categorical(name, list(space.choices))
    if space.type is ParamKind.int:
        return trial.suggest_int(name, int(space.low), int(space.high), step=int(space.step or 1), log=space.log)
    return trial.suggest_float(name, space.low, space.high, step=space.step, log=space.log)


def trial_config(cfg: TuneConfig, sampled: dict) -> tuple[TrainConfig, list[str]]:
    """The `qnav train` config of one trial: the space's fixed overrides, the command's, then the sampled ones."""
    seeds = ",".join(str(s) for s in cfg.eval_seeds)  # scored on seeds no report uses (metrics.md)
    overrides = [*cfg.space.overrides, *cfg.train, f"eval.interim_every={cfg.interim_every}", f"eval.seeds=[{seeds}]"]
    overrides += [f"{key}={value}" for key, value in sampled.items()]
    return OmegaConf.to_object(compose("train", overrides=overrides)), overrides


JOURNAL = "journal:"  # storage=journal:<path>: Optuna's journal file, which takes many writers


def storage_url(cfg: TuneConfig, shared: bool = False) -> str:
    """The study's storage; `shared`: written by several workers at once (the default is then a journal file)."""
    if cfg.storage:
        if shared and cfg.storage.startswith("sqlite:"):
            raise ValueError(
                f"storage={cfg.storage}: a SQLite file takes one writer, and tune workers write together: use "
                f"{JOURNAL}<path> (Optuna's journal file; null: outputs/optuna.journal) or a database server"
            )
        return cfg.storage
    tracking.OUTPUTS.mkdir(exist_ok=True)
    if shared:
        return f"{JOURNAL}{(tracking.OUTPUTS / 'optuna.journal').resolve()}"
    return f"sqlite:///{(tracking.OUTPUTS / 'optuna.db').resolve()}"


def make_study(cfg: TuneConfig, shared: bool = False) -> optuna.Study:
    url = storage_url(cfg, shared)
    if url.startswith(JOURNAL):
        path = url.removeprefix(JOURNAL)
        storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(path))
    else:  # heartbeats let a rerun fail (and retry once) a trial whose process died
        storage = optuna.storages.RDBStorage(
            url,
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
    # Seeded, but not the same stream again when a rerun resumes the study, nor in two workers
    study.sampler = optuna.samplers.TPESampler(seed=cfg.seed + 1000 * cfg.worker + len(study.trials))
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


FINISHED = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)


def check(cfg: TuneConfig) -> TrainConfig:
    """The trials' fixed overrides and each dimension at its bounds or choices, before anything is created."""
    base, _ = trial_config(cfg, {})
    for name, value_range in cfg.space.params.items():
        for value in value_range.choices or [value_range.low, value_range.high]:
            trial_config(cfg, {name: int(value) if value_range.type is ParamKind.int else value})
    return base


def open_study(cfg: TuneConfig, shared: bool) -> tuple[optuna.Study, Sweep]:
    """The study (created or resumed) and its MLflow parent run."""
    uri = cfg.tracking.tracking_uri or tracking.default_tracking_uri()
    experiment_id = tracking.setup_experiment(uri, experiment_name(cfg.tracking, check(cfg).scenario.name))
    study = make_study(cfg, shared)
    return study, open_parent(cfg, study, uri, experiment_id)


def run_trials(cfg: TuneConfig, study: optuna.Study, sweep: Sweep, out_dir: Path) -> None:
    """Run trials until the study holds `cfg.n_trials` finished ones (counting those other workers run now)."""
    space, uri = cfg.space, sweep.tracking_uri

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

    counted = (*FINISHED, optuna.trial.TrialState.RUNNING)  # the trials other workers run count: no overshoot
    if len(study.get_trials(deepcopy=False, states=FINISHED)) < cfg.n_trials:
        enough = optuna.study.MaxTrialsCallback(cfg.n_trials, states=counted)
        study.optimize(objective, callbacks=[enough], catch=(), show_progress_bar=cfg.progress)


MIN_TRIALS_FOR_IMPORTANCE = 10  # below it PED-ANOVA rates every parameter alike, which would mislead


def optuna_plots(study: optuna.Study, out_dir: Path) -> list[Path]:
    """Optuna's own pictures of the study (its matplotlib backend): `study_history.png` (each trial's objective
    and the best so far), `intermediate_values.png` (the interim evaluations the pruner judged), `slice.png`
    (objective against each parameter) and, from 10 finished trials, `param_importances.png` (PED-ANOVA, which
    needs no scikit-learn). A picture the trials cannot make yet (none finished) is left out."""
    import matplotlib
    import matplotlib.pyplot as plt
    import numpy as np
    from optuna.visualization import matplotlib as pictures

    complete = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    if not complete:
        return []
    plots = {"study_history": pictures.plot_optimization_history, "slice": pictures.plot_slice}
    if any(t.intermediate_values for t in study.get_trials(deepcopy=False)):
        plots["intermediate_values"] = pictures.plot_intermediate_values
    if len(complete) >= MIN_TRIALS_FOR_IMPORTANCE:
        evaluator = optuna.importance.PedAnovaImportanceEvaluator()
        plots["param_importances"] = lambda s: pictures.plot_param_importances(s, evaluator=evaluator)
    written = []
    for name, plot in plots.items():
        with matplotlib.rc_context(), warnings.catch_warnings():  # Optuna sets a global style
            warnings.simplefilter("ignore", UserWarning)  # a parameter sampled at one value: a flat axis
            axes = plot(study)
            figure = np.atleast_1d(axes).flat[0].figure
            figure.set_size_inches(max(8, figure.get_figwidth()), 4.5)
            figure.tight_layout()
            figure.savefig(out_dir / f"{name}.png", dpi=110)
            plt.close(figure)
        written.append(out_dir / f"{name}.png")
    return written


def summarise(cfg: TuneConfig, study: optuna.Study, sweep: Sweep, out_dir: Path, failed: bool) -> None:
    """The trials' table and history into the parent run, which ends; the best trial on the terminal."""
    out_dir.mkdir(parents=True, exist_ok=True)
    frame = trials_frame(study)
    frame.to_csv(out_dir / "trials.csv", index=False)
    client = MlflowClient(sweep.tracking_uri)
    for path in [out_dir / "trials.csv", *optuna_plots(study, out_dir)]:
        client.log_artifact(sweep.parent_run_id, str(path))
    shown = ["objective", "targets_per_1k", "contacts_per_1k"]
    finish_parent(sweep, out_dir, "objective", str(cfg.space.direction), shown, failed)
    print(frame.to_markdown(index=False, floatfmt=".4g"))
    if any(t.state == optuna.trial.TrialState.COMPLETE for t in study.trials):
        best = study.best_trial
        print(f"best: trial {best.number}, objective {best.value:.4g}, {best.params}")
    print(f"qnav compare sweep={sweep.sweep_id}   # the trials' MLflow runs")


def announce(cfg: TuneConfig, study: optuna.Study, sweep: Sweep, shared: bool) -> None:
    done = len(study.get_trials(deepcopy=False, states=FINISHED))
    print(
        f"qnav: study {cfg.space.study} in {storage_url(cfg, shared)}: {done} trials done, "
        f"{max(cfg.n_trials - done, 0)} to run; MLflow parent run {sweep.parent_run_id}"
    )


@hydra_app("tune")
def main(cfg: TuneConfig) -> None:
    shared = HydraConfig.get().mode == RunMode.MULTIRUN
    if shared:  # one worker of several: `StudyCallback` opened the study and its parent run, and sums up
        sweep = Sweep.current()
        if sweep is None:
            fail("tune workers (qnav tune -m worker=...) need the study's callback: hydra.callbacks.study")
        run_trials(cfg, make_study(cfg, shared), sweep, run_dir())
        return
    try:
        study, sweep = open_study(cfg, shared)
    except ValueError as error:
        fail(str(error))
    announce(cfg, study, sweep, shared)
    failed = True
    try:
        run_trials(cfg, study, sweep, run_dir())
        failed = False
    finally:
        summarise(cfg, study, sweep, run_dir(), failed)


class StudyCallback(Callback):
    """`qnav tune -m worker=...`: before the workers start, the study and its parent run (exported to the jobs as
    a sweep); when they end, the summary, in the launching process."""

    def __init__(self) -> None:
        self.opened: tuple[TuneConfig, optuna.Study, Sweep] | None = None

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        mark_started()
        check_launcher(config.hydra.launcher)
        jobs = job_configs(config, "tune") or []
        if len({(c.space.study, c.storage) for c in jobs}) > 1:
            print("qnav: tune workers share one study: sweep `worker` only", file=sys.stderr)
            raise SystemExit(2)
        try:
            cfg = jobs[0]
            study, sweep = open_study(cfg, shared=True)
        except ValueError as error:
            print(f"qnav: {error}", file=sys.stderr)
            raise SystemExit(2) from None
        sweep.export()
        announce(cfg, study, sweep, shared=True)
        print(f"qnav: {len(jobs)} workers share it")
        self.opened = (cfg, study, sweep)
        atexit.register(self._finish, config, True)  # a failed worker ends the multirun before on_multirun_end

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        self._finish(config, failed=False)

    def _finish(self, config: DictConfig, failed: bool) -> None:
        if self.opened is None:
            return
        (cfg, study, sweep), self.opened = self.opened, None
        summarise(cfg, study, sweep, Path(str(config.hydra.sweep.dir)), failed)

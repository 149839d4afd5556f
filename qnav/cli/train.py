"""`qnav train`: one training run (`qnav.training.run`): the paper's Algorithm 2 on TorchRL parts, tracked in
MLflow, ending with the brain and its evaluation; `resume=<run dir | run id>` continues one."""

from __future__ import annotations

import re
from pathlib import Path

from omegaconf import OmegaConf

from qnav.cli.app import fail, hydra_app, multirun_job, run_dir
from qnav.cli.schema import TrainConfig

# MLflow and the training stack are imported once the config is composed and checked: a bad override fails without
# waiting on their imports, which cost more than composing and checking (BENCHMARKS.md, "A bad override").
CONFIG = "config.yaml"  # what run_training saves in a run dir before its MLflow run begins
RUN_ID = re.compile(r"[0-9a-f]{32}")  # MLflow's run ids


def resolve_resume(resume: str) -> Path:
    """The run dir of `resume`: a `qnav train` run dir (it holds config.yaml), or an MLflow run id tagged with one."""
    import mlflow

    path = Path(resume)
    if (path / CONFIG).exists():
        return path
    try:
        run = mlflow.get_run(resume)
    except mlflow.exceptions.MlflowException:
        fail(f"resume={resume!r} is neither a qnav train run dir (with {CONFIG}) nor a known MLflow run id")
    path = Path(run.data.tags.get("qnav.run_dir", ""))
    if not (path / CONFIG).exists():
        fail(f"resume={resume}: the run's dir {path} holds no {CONFIG}: nothing to resume from")
    return path


def run_of(out_dir: Path) -> str | None:
    """The MLflow run whose run dir is `out_dir` (tag `qnav.run_dir`), if one began."""
    import mlflow

    found = mlflow.search_runs(
        search_all_experiments=True,
        filter_string=f"tags.`qnav.run_dir` = '{out_dir.resolve()}'",
        output_format="list",
    )
    return found[0].info.run_id if found else None


def rerun(out_dir: Path) -> str:
    """What to run instead of resuming a run that never began: the same command line, from its .hydra/."""
    overrides = out_dir / ".hydra" / "overrides.yaml"
    if not overrides.exists():
        return "start it anew with the same overrides"
    return "start it anew: qnav train " + " ".join(str(o) for o in OmegaConf.load(overrides))


@hydra_app("train")
def main(cfg: TrainConfig) -> None:
    import mlflow

    from qnav.tracking.sweeps import open_experiment
    from qnav.training.checkpoint import CheckpointError, check_network, latest_checkpoint, network_record
    from qnav.training.run import run_training

    if cfg.resume and not (Path(cfg.resume) / CONFIG).exists() and not RUN_ID.fullmatch(cfg.resume):
        fail(f"resume={cfg.resume!r} is neither a qnav train run dir (with {CONFIG}) nor an MLflow run id")
    experiment_id, sweep_tags = open_experiment(cfg.tracking, cfg.scenario.name, multirun_job())
    out_dir, run_id = run_dir(), None
    if cfg.resume:
        resume = cfg.resume
        out_dir = resolve_resume(resume)
        saved = OmegaConf.load(out_dir / CONFIG)
        cfg = OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(TrainConfig), saved))
        try:
            found = latest_checkpoint(out_dir)
            if found is not None:
                check_network(found[0], found[1], network_record(cfg.network))
        except CheckpointError as error:
            fail(str(error))
        run_id = found[0]["mlflow_run_id"] if found is not None else run_of(out_dir)
        if run_id is None:
            fail(f"resume={resume}: {out_dir} was stopped before its MLflow run began: {rerun(out_dir)}")
        if found is None:
            print(f"qnav: {out_dir} stopped before its first checkpoint: training again from frame 0 in run {run_id}")
        experiment_id = mlflow.get_run(run_id).info.experiment_id
    run_training(cfg, out_dir, experiment_id, sweep_tags, run_id)

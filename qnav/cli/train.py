"""`qnav train`: one training run (`qnav.training.run`): the paper's Algorithm 2 on TorchRL parts, tracked in
MLflow, ending with the brain and its evaluation; `resume=<run dir | run id>` continues one."""

from __future__ import annotations

from pathlib import Path

from omegaconf import OmegaConf

from qnav.cli.app import hydra_app, multirun_job, run_dir
from qnav.cli.schema import TrainConfig

# MLflow and the training stack are imported once the config is composed and checked: a bad override fails in a
# few seconds (5 s here, against 12 s when they were imported first: BENCHMARKS.md, session 15).


def resolve_resume(resume: str) -> Path:
    """The run dir of `resume`: a directory holding a checkpoint, or an MLflow run id tagged with one."""
    import mlflow

    from qnav.training.loop import CHECKPOINT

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
    import mlflow
    import torch

    from qnav.tracking.sweeps import open_experiment
    from qnav.training.loop import CHECKPOINT
    from qnav.training.run import run_training

    experiment_id, sweep_tags = open_experiment(cfg.tracking, cfg.scenario.name, multirun_job())
    out_dir, run_id = run_dir(), None
    if cfg.resume:
        out_dir = resolve_resume(cfg.resume)
        saved = OmegaConf.load(out_dir / "config.yaml")
        cfg = OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(TrainConfig), saved))
        run_id = torch.load(out_dir / CHECKPOINT, weights_only=True)["mlflow_run_id"]
        experiment_id = mlflow.get_run(run_id).info.experiment_id
    run_training(cfg, out_dir, experiment_id, sweep_tags, run_id)

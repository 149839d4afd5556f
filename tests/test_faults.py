"""A training killed again and again (SIGKILL at random moments), resumed each time, ends as if never killed."""

import os
import random
import signal
import subprocess
import sys
import time

import mlflow
import pytest
from mlflow import MlflowClient

TINY = [
    "algo.total_frames=12288",
    "algo.warmup_frames=512",
    "algo.batch_size=64",
    "algo.updates_per_batch=2",
    "collector.num_envs=8",
    "collector.frames_per_batch=256",
    "collector.compile_sim=false",
    # the default collector.workers=1: the worlds are stepped in a collector process, which dies with each kill
    "eval.steps=50",
    "eval.num_envs=4",
    "eval.seeds=[0,1]",
    "scenario.max_steps=100",
    "tracking.checkpoint_every=1024",
    "progress=false",
]


def train(tmp_path, *overrides) -> subprocess.Popen:
    args = [sys.executable, "-m", "qnav.cli", "train", *TINY, f"tracking.tracking_uri=sqlite:///{tmp_path / 'db'}"]
    return subprocess.Popen([*args, *overrides], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


@pytest.mark.slow  # eleven starts of `qnav train` and an uninterrupted one: about two to four minutes
def test_ten_sigkills_at_random_moments_leave_one_run_and_the_uninterrupted_brain(tmp_path):
    whole = train(tmp_path, f"hydra.run.dir={tmp_path / 'whole'}", "tracking.experiment=whole")
    assert whole.wait(timeout=600) == 0, whole.stderr.read()[-3000:]

    run_dir, moments = tmp_path / "killed", random.Random(0)
    process = train(tmp_path, f"hydra.run.dir={run_dir}", "tracking.experiment=killed")
    kills = 0
    while kills < 10:
        if not (run_dir / "checkpoint.pt").exists():  # nothing to resume from yet: wait for the first checkpoint
            assert process.poll() is None, process.stderr.read()[-3000:]
            time.sleep(0.05)
            continue
        time.sleep(moments.uniform(0.0, 6.0))  # start-up, loading, training, checkpointing, evaluating: any of them
        if process.poll() is not None:
            break  # it finished before this kill: the run is whole
        os.kill(process.pid, signal.SIGKILL)
        process.wait()
        kills += 1
        process = train(tmp_path, f"resume={run_dir}", f"hydra.run.dir={tmp_path / f'resumed{kills}'}")
    assert process.wait(timeout=600) == 0, process.stderr.read()[-3000:]
    assert kills >= 8, kills  # nearly all landed before the run was done

    brains = [d / "brain" / "brain.safetensors" for d in (tmp_path / "whole", run_dir)]
    assert brains[1].read_bytes() == brains[0].read_bytes()
    mlflow.set_tracking_uri(f"sqlite:///{tmp_path / 'db'}")
    runs = mlflow.search_runs(experiment_names=["killed"], output_format="list")
    (run,) = [r for r in runs if "mlflow.parentRunId" not in r.data.tags]  # one training run, resumed each time
    assert {r.info.status for r in runs} == {"FINISHED"}  # it and its evaluation's child runs
    client = MlflowClient()
    for name in ("train.loss", "train.reward_per_step", "train.epsilon"):
        steps = [m.step for m in client.get_metric_history(run.info.run_id, name)]
        assert steps and len(steps) == len(set(steps)), (name, steps)  # no step logged twice

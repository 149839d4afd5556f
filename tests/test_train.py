"""`qnav train` end to end on tiny budgets: MLflow run, brain, resume after SIGKILL, bad overrides."""

import contextlib
import os
import signal
import subprocess
import time
import warnings
from pathlib import Path

import mlflow
import pandas as pd
import pytest
import torch

from qnav import tracking
from qnav.agents.brain import load_brain
from qnav.cli.app import Terminated


def uri(tmp_path):
    return f"sqlite:///{tmp_path / 'mlflow.db'}"  # run_qnav's store


def runs(tmp_path, experiment="qnav-dynamic"):
    mlflow.set_tracking_uri(uri(tmp_path))
    return mlflow.search_runs(experiment_names=[experiment], output_format="list")


def test_train_logs_a_run_with_params_metrics_and_the_brain(tmp_path, run_qnav):
    result = run_qnav.train(f"hydra.run.dir={tmp_path / 'run'}", "tracking.register=true")
    assert result.returncode == 0, result.stderr[-3000:]
    parents = [r for r in runs(tmp_path) if "mlflow.parentRunId" not in r.data.tags]
    children = [r for r in runs(tmp_path) if "mlflow.parentRunId" in r.data.tags]
    (run,) = parents
    assert run.info.status == "FINISHED" and run.info.run_name == "dynamic-dueling-linear-s0"
    (child,) = children  # the end-of-training evaluation on the listed scenarios (default: its own)
    assert child.data.tags["mlflow.parentRunId"] == run.info.run_id and child.info.run_name == "eval-brain-dynamic"
    assert "collision_index_mean" in child.data.metrics and "safety_rate" in child.data.metrics
    child_files = {a.path for a in mlflow.MlflowClient().list_artifacts(child.info.run_id)}
    assert {"fig5_clearance.png", "trajectory.png", "episode.gif", "steps.parquet"} <= child_files
    assert run.data.params["algo.gamma"] == "0.98" and run.data.params["scenario.n_obstacles"] == "25"
    for key in ("reward_per_step", "targets_per_1k", "contacts_per_1k", "loss", "q_mean", "epsilon", "frames_per_s"):
        assert f"train.{key}" in run.data.metrics, key
    # the brain's final figures under metrics.md's names (as in an evaluate run), the random baseline's prefixed
    assert run.data.metrics["targets_per_1k"] == child.data.metrics["targets_per_1k"]
    assert "collision_index_mean_ci95" in run.data.metrics and "random.contacts_per_1k" in run.data.metrics
    assert run.data.tags["qnav.scenario"] == "dynamic" and run.data.tags["qnav.network"] == "dueling"
    client = mlflow.MlflowClient()
    names = {a.path for a in client.list_artifacts(run.info.run_id)}
    assert {"brain", "config.yaml", "learning_curves.png", "learning_curves.csv"} <= names
    assert {a.path for a in client.list_artifacts(run.info.run_id, "brain")} == {
        "brain/brain.json",
        "brain/brain.safetensors",
    }
    history = client.get_metric_history(run.info.run_id, "train.reward_per_step")
    assert len(history) == 12 and history[-1].step == 3072  # one row per collector batch
    brain = load_brain(f"runs:/{run.info.run_id}/brain")
    local = load_brain(tmp_path / "run" / "brain")
    obs = torch.randn(32, 152)
    assert torch.equal(brain.act(obs), local.act(obs))
    # the MLflow model, registered as qnav-<scenario>: qnav reads its safetensors, pyfunc predicts the same actions
    registered = load_brain("models:/qnav-dynamic/1")
    assert torch.equal(registered.act(obs), local.act(obs))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = mlflow.pyfunc.load_model("models:/qnav-dynamic/1")
        assert (model.predict(obs.numpy()) == local.act(obs).numpy()).all()
    assert not [w for w in caught if "type hint" in str(w.message)]  # predict's annotations satisfy MLflow
    assert tuple(model.metadata.signature.inputs.to_dict()[0]["tensor-spec"]["shape"]) == (-1, 152)
    assert local.spec["provenance"]["figures"]["dynamic"]["reward_per_step"] == run.data.metrics["reward_per_step"]


def test_the_final_evaluation_of_a_continuing_scenario_is_at_steady_state(tmp_path, run_qnav):
    window = ["eval.burn_in=300", "eval.min_ticks=4000"]  # 2 seeds x 4 worlds: 500 ticks each after 300
    continuing = ["experiment=waterworld", "scenario.max_steps=null"]
    result = run_qnav.train(*continuing, *window, f"hydra.run.dir={tmp_path / 'run'}")
    assert result.returncode == 0, result.stderr[-3000:]
    (run,) = [r for r in runs(tmp_path, "qnav-waterworld") if "mlflow.parentRunId" not in r.data.tags]
    metrics = run.data.metrics
    assert metrics["burn_in"] == 300 and metrics["robot_ticks"] == 4000  # eval.steps=50 raised to 500
    assert metrics["random.burn_in"] == 300 and metrics["reward_per_step_n"] == 2
    seeds = (tmp_path / "run" / "eval_waterworld" / "seeds.csv").read_text().splitlines()
    assert seeds[0].startswith("seed,") and len(seeds) == 3  # the per-seed figures behind the intervals
    assert "burn-in 300 ticks, 4,000 robot-ticks" in (tmp_path / "run" / "eval_waterworld" / "summary.md").read_text()


@pytest.mark.slow  # 40k frames with a SIGKILL in between: about 80 s
@pytest.mark.parametrize("workers", [0, 1])
def test_resume_after_sigkill_continues_frames_and_run(tmp_path, workers, run_qnav):
    run_dir = tmp_path / "run"
    overrides = ["algo.total_frames=40960", "tracking.checkpoint_every=2048", f"collector.workers={workers}"]
    process = start_training(run_qnav, *overrides, f"hydra.run.dir={run_dir}")
    checkpoint = run_dir / "checkpoint.pt"
    deadline = time.time() + 300
    while not checkpoint.exists() and time.time() < deadline and process.poll() is None:
        time.sleep(0.2)
    assert checkpoint.exists(), process.stdout.read() if process.poll() is not None else "no checkpoint in time"
    time.sleep(1.0)
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    saved = torch.load(checkpoint, weights_only=True)
    assert 2048 <= saved["frames"] < 40960
    (killed,) = runs(tmp_path)
    assert killed.info.status == "RUNNING"

    result = run_qnav.train(f"resume={run_dir}", f"hydra.run.dir={tmp_path / 'resumed'}")
    assert result.returncode == 0, result.stderr[-3000:]
    (run,) = [r for r in runs(tmp_path) if "mlflow.parentRunId" not in r.data.tags]  # the same run, finished
    assert run.info.run_id == killed.info.run_id and run.info.status == "FINISHED"
    final = torch.load(checkpoint, weights_only=True)
    assert final["frames"] >= 40960 and final["egreedy"]["frames"] == final["frames"]
    steps = [m.step for m in mlflow.MlflowClient().get_metric_history(run.info.run_id, "train.epsilon")]
    assert max(steps) >= 40960 and any(s > saved["frames"] for s in steps)
    assert len(steps) == len(set(steps)), "a metric step was logged twice"


def start_training(run_qnav, *overrides):
    """A tiny `qnav train` left running, its stdout and stderr together in `stdout`."""
    return run_qnav.start_train(*overrides, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)


def children_of(pid: int) -> list[int]:
    found = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout.split()
    return [int(child) for child in found]


def alive(pid: int) -> bool:
    """Running (not gone, not a zombie waiting to be reaped)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError):
        return False


@pytest.mark.slow  # two short training runs with a collector process: about a minute
@pytest.mark.parametrize("how", ["sigkill", "ctrl-c", "sigterm"])
def test_collector_processes_end_with_the_run(tmp_path, how, run_qnav):
    run_dir = tmp_path / "run"
    overrides = ["collector.workers=1", "algo.total_frames=4000000", "tracking.checkpoint_every=2048"]
    process = start_training(run_qnav, *overrides, f"hydra.run.dir={run_dir}")
    try:
        signal_and_check(process, run_dir, how)
        if how != "sigkill":  # a SIGKILLed run stays RUNNING, for `resume=` to continue
            (run,) = runs(tmp_path)
            cause, code = ("Ctrl-C", 130) if how == "ctrl-c" else ("SIGTERM", 143)
            assert run.info.status == "KILLED" and run.data.tags["qnav.error"] == f"interrupted ({cause})"
            assert process.returncode == code
    finally:  # nothing of this test outlives it, whatever fails
        for pid in [process.pid, *children_of(process.pid)]:
            if alive(pid):
                os.kill(pid, signal.SIGKILL)


def signal_and_check(process, run_dir, how):
    deadline = time.time() + 300
    while not (run_dir / "checkpoint.pt").exists() and time.time() < deadline and process.poll() is None:
        time.sleep(0.5)  # until batches flow from the collector process
    assert (run_dir / "checkpoint.pt").exists(), "no checkpoint in time"
    workers = [c for c in children_of(process.pid) if "resource_tracker" not in Path(f"/proc/{c}/cmdline").read_text()]
    assert workers, "no collector process"
    if how != "ctrl-c":  # `kill`, SLURM's `scancel`: the parent alone gets the signal
        os.kill(process.pid, signal.SIGKILL if how == "sigkill" else signal.SIGTERM)
    else:  # Ctrl-C in a terminal interrupts the whole foreground process group
        for pid in [process.pid, *workers]:
            os.kill(pid, signal.SIGINT)
    process.wait(timeout=120)
    deadline = time.time() + 30
    while time.time() < deadline and any(alive(w) for w in workers):
        time.sleep(0.5)
    assert not any(alive(w) for w in workers), "a collector process outlived its run"
    assert process.returncode != 0


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("algo.lr=-1", "algo.lr: must be > 0"),
        pytest.param("algo.gamma=1.5", "algo.gamma: must be in [0, 1]", marks=pytest.mark.slow),
        pytest.param("epsilon.start=2", "epsilon.start: must be in [0, 1]", marks=pytest.mark.slow),
        ("scenario.n_obstacles=-4", "n_obstacles: must be >= 0"),
        ("algo.lrr=0.1", "lrr"),
        ("network=papper", "papper"),
        pytest.param("algo.optimizer=rmsprop", "rmsprop", marks=pytest.mark.slow),
    ],
)
def test_bad_overrides_fail_before_any_run(tmp_path, override, message, run_qnav):
    result = run_qnav.train(override, f"hydra.run.dir={tmp_path / 'run'}")
    assert result.returncode != 0 and message in result.stderr, result.stderr[-2000:]
    assert not (tmp_path / "mlflow.db").exists() and not (tmp_path / "run" / "brain").exists()


@pytest.mark.heavy
def test_a_run_that_fails_ends_failed_with_its_error_and_one_interrupted_ends_killed(tmp_path):
    mlflow.set_tracking_uri(uri(tmp_path))
    experiment = mlflow.create_experiment("faults", artifact_location=(tmp_path / "artifacts").as_uri())
    for error, status in [
        (RuntimeError("disk full"), "FAILED"),
        (KeyboardInterrupt(), "KILLED"),
        (Terminated("SIGTERM"), "KILLED"),
    ]:
        with pytest.raises(type(error)), tracking.tracked_run(experiment_id=experiment) as run:
            raise error
        finished = mlflow.get_run(run.info.run_id)
        assert finished.info.status == status and mlflow.active_run() is None
        if isinstance(error, Terminated):
            assert finished.data.tags["qnav.error"] == "interrupted (SIGTERM)"
        if status == "FAILED":
            assert finished.data.tags["qnav.error"] == "RuntimeError: disk full"
            text = mlflow.artifacts.load_text(f"runs:/{run.info.run_id}/error.txt")
            assert "Traceback" in text and "disk full" in text


def test_resume_of_an_unknown_run_is_a_clear_error(tmp_path, run_qnav):
    result = run_qnav.train("resume=nonexistent-run", f"hydra.run.dir={tmp_path / 'run'}")
    assert result.returncode != 0 and "resume='nonexistent-run'" in result.stderr


def test_shaping_changes_the_reward_trained_on_not_the_one_evaluated(tmp_path, run_qnav):
    # only the safety penalty pays: x100 while training (about -0.5 a step near obstacles), x1 when evaluated
    reward_terms = ["scenario.reward.target=0", "scenario.reward.obstacle=0", "shaping.safety_scale=100"]
    result = run_qnav.train(*reward_terms, "algo.total_frames=1024", f"hydra.run.dir={tmp_path / 'run'}")
    assert result.returncode == 0, result.stderr[-3000:]
    (run,) = [r for r in runs(tmp_path) if "mlflow.parentRunId" not in r.data.tags]
    trained, evaluated = run.data.metrics["train.reward_per_step"], run.data.metrics["reward_per_step"]
    assert trained < -0.05 < -0.02 < evaluated <= 0, (trained, evaluated)
    assert load_brain(tmp_path / "run" / "brain").spec["scenario"]["reward"]["safety_penalty"] == 0.1


def test_with_a_moving_average_the_brain_is_the_average_of_the_weights_not_the_last(tmp_path, run_qnav):
    from safetensors.torch import load_file

    result = run_qnav.train("algo.ema_decay=0.9", f"hydra.run.dir={tmp_path / 'run'}")
    assert result.returncode == 0, result.stderr[-3000:]
    state = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)
    brain = load_file(tmp_path / "run" / "brain" / "brain.safetensors")
    average = {k.removeprefix("module."): v for k, v in state["weight_average"].items() if k != "n_averaged"}
    online = {k.removeprefix("value_network_params.module.0.module."): v for k, v in state["loss"].items()}
    assert state["weight_average"]["n_averaged"] == state["updates"] == 22  # one average per gradient step
    assert brain.keys() == average.keys() and all(torch.equal(brain[k], average[k]) for k in brain)
    assert not any(torch.equal(brain[k], online[k]) for k in brain)


LEVERS = ["algo.prioritized=true", "algo.lr_schedule=cosine", "algo.ema_decay=0.99"]  # the optional DQN levers


@pytest.mark.parametrize(
    "when, workers, levers",
    [
        pytest.param("between checkpoints", 0, [], marks=pytest.mark.slow, id="between checkpoints-0"),
        pytest.param("between checkpoints", 1, [], id="between checkpoints-1"),  # the default pipeline
        pytest.param("while writing one", 0, [], marks=pytest.mark.slow, id="while writing one-0"),
        pytest.param("while writing one", 2, [], marks=pytest.mark.slow, id="while writing one-2"),
        pytest.param("between checkpoints", 0, LEVERS, marks=pytest.mark.slow, id="between checkpoints-0-levers"),
    ],
)
def test_a_killed_run_resumes_to_the_same_brain_bit_for_bit(tmp_path, when, workers, levers, run_qnav):
    """The checkpoint holds the replay memory (with its priorities), the worlds (in this process, or in the
    collector processes), the collector's carried step and batches asked for, the lr schedule, the weights' moving
    average, every generator and counter: the resumed run is the uninterrupted one."""
    budget = ["algo.total_frames=8192", "tracking.checkpoint_every=1024", f"collector.workers={workers}", *levers]
    result = run_qnav.train(*budget, f"hydra.run.dir={tmp_path / 'whole'}")
    assert result.returncode == 0, result.stderr[-3000:]

    run_dir = tmp_path / "killed"
    process = start_training(run_qnav, *budget, f"hydra.run.dir={run_dir}")
    checkpoint, deadline, saved = run_dir / "checkpoint.pt", time.time() + 300, 0
    while saved < 2048 and time.time() < deadline and process.poll() is None:
        time.sleep(0.1)
        with contextlib.suppress(FileNotFoundError, RuntimeError, EOFError):
            saved = torch.load(checkpoint, weights_only=True)["frames"]
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    state = torch.load(checkpoint, weights_only=True)
    saved = state["frames"]
    assert 2048 <= saved < 8192, saved  # killed while training, not after
    assert ("lr_schedule" in state and "sampler" in state["replay"] and "weight_average" in state) == bool(levers)
    if when == "while writing one":  # what a kill inside torch.save leaves: a partial file beside the last one
        checkpoint.with_name(f"{checkpoint.name}.tmp").write_bytes(checkpoint.read_bytes()[:1000])

    result = run_qnav.train(f"resume={run_dir}", f"hydra.run.dir={tmp_path / 'resumed'}")
    assert result.returncode == 0, result.stderr[-3000:]
    whole, resumed = (d / "brain" / "brain.safetensors" for d in (tmp_path / "whole", run_dir))
    assert resumed.read_bytes() == whole.read_bytes()
    curves = [pd.read_csv(d / "learning_curves.csv") for d in (tmp_path / "whole", run_dir)]
    pd.testing.assert_frame_equal(*(c.drop(columns="frames_per_s") for c in curves))  # the whole history

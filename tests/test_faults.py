"""Faults a user meets: a training killed at any moment, damaged or foreign files, a full disk, a store whose
processes died; each ends in one clear line, and nothing good is lost."""

import contextlib
import errno
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import mlflow
import pandas as pd
import pytest
import torch
from helpers.cli import TINY
from hydra import compose, initialize_config_dir
from mlflow import MlflowClient
from omegaconf import OmegaConf
from test_sweeps import free_port, wait_for

import qnav.agents.brain as brain_module
import qnav.cli
import qnav.training.checkpoint as checkpoint_module
from qnav import tracking
from qnav.cli import schema
from qnav.cli.app import to_object
from qnav.training.checkpoint import (
    CHECKPOINT,
    FORMAT,
    PREVIOUS,
    CheckpointError,
    check_network,
    latest_checkpoint,
    read_checkpoint,
    save_checkpoint,
)
from qnav.training.run import run_training

KILLED = ["algo.total_frames=12288", "tracking.checkpoint_every=1024"]  # after debug=tiny: 12 batches to kill in


def train(run_qnav, *overrides, stdout=subprocess.DEVNULL) -> subprocess.Popen:
    return run_qnav.start_train(*KILLED, *overrides, stdout=stdout, stderr=subprocess.PIPE)


@pytest.mark.slow  # eleven starts of `qnav train` and an uninterrupted one: about two to four minutes
def test_ten_sigkills_at_random_moments_leave_one_run_and_the_uninterrupted_brain(tmp_path, run_qnav):
    whole = train(run_qnav, f"hydra.run.dir={tmp_path / 'whole'}", "tracking.experiment=whole")
    assert whole.wait(timeout=600) == 0, whole.stderr.read()[-3000:]

    run_dir, moments = tmp_path / "killed", random.Random(0)
    process = train(run_qnav, f"hydra.run.dir={run_dir}", "tracking.experiment=killed")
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
        process = train(run_qnav, f"resume={run_dir}", f"hydra.run.dir={tmp_path / f'resumed{kills}'}")
    assert process.wait(timeout=600) == 0, process.stderr.read()[-3000:]
    assert kills >= 8, kills  # nearly all landed before the run was done

    brains = [d / "brain" / "brain.safetensors" for d in (tmp_path / "whole", run_dir)]
    assert brains[1].read_bytes() == brains[0].read_bytes()
    mlflow.set_tracking_uri(run_qnav.store)
    runs = mlflow.search_runs(experiment_names=["killed"], output_format="list")
    (run,) = [r for r in runs if "mlflow.parentRunId" not in r.data.tags]  # one training run, resumed each time
    assert {r.info.status for r in runs} == {"FINISHED"}  # it and its evaluation's child runs
    client = MlflowClient()
    for name in ("train.loss", "train.reward_per_step", "train.epsilon"):
        steps = [m.step for m in client.get_metric_history(run.info.run_id, name)]
        assert steps and len(steps) == len(set(steps)), (name, steps)  # no step logged twice


# ---- the checkpoint file: the last two kept, damaged or foreign ones named in one line, a full disk survived

STATE = {"frames": 1024, "loss": {"w": torch.ones(3)}, "optimizer": {"state": {}}, "mlflow_run_id": "r1"}
NETWORK = {"hidden": [8], "activation": "relu"}


def write_two(run_dir) -> None:
    save_checkpoint(run_dir, {**STATE, "frames": 1024}, NETWORK)
    save_checkpoint(run_dir, {**STATE, "frames": 2048}, NETWORK)


def test_the_last_two_checkpoints_are_kept_and_the_newest_is_resumed(tmp_path):
    write_two(tmp_path)
    save_checkpoint(tmp_path, {**STATE, "frames": 3072}, NETWORK)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([CHECKPOINT, PREVIOUS])
    record, path = latest_checkpoint(tmp_path)
    assert path.name == CHECKPOINT and record["frames"] == 3072 and record["format"] == FORMAT
    assert read_checkpoint(tmp_path / PREVIOUS)["frames"] == 2048
    assert latest_checkpoint(tmp_path / "none") is None


@pytest.mark.parametrize("damage", ["truncated", "garbled", "empty", "a list"])
def test_a_damaged_checkpoint_is_named_and_the_previous_one_resumes(tmp_path, damage, caplog):
    write_two(tmp_path)
    last = tmp_path / CHECKPOINT
    good = last.read_bytes()
    damaged = {
        "truncated": good[: len(good) // 2],
        "garbled": bytes(b ^ 0x5A for b in good),
        "empty": b"",
        "a list": None,
    }[damage]
    if damaged is None:
        torch.save([1, 2], last)
    else:
        last.write_bytes(damaged)
    with pytest.raises(CheckpointError) as error:
        read_checkpoint(last)
    message = str(error.value)
    assert message.startswith(f"{last}: ") and "\n" not in message
    with caplog.at_level("WARNING", logger="qnav"):
        record, path = latest_checkpoint(tmp_path)
    assert path.name == PREVIOUS and record["frames"] == 1024  # nothing lost but the damaged one
    assert f"{last}: " in caplog.text and "resuming from the previous checkpoint" in caplog.text
    (tmp_path / PREVIOUS).write_bytes(b"junk")
    with pytest.raises(CheckpointError) as both:
        latest_checkpoint(tmp_path)
    assert str(both.value).count(str(tmp_path)) == 2 and "\n" not in str(both.value)


def test_a_checkpoint_of_another_format_or_network_is_refused_in_one_line(tmp_path):
    torch.save({**STATE, "format": 99, "qnav_version": "9.0"}, tmp_path / CHECKPOINT)
    with pytest.raises(CheckpointError, match=r"checkpoint format 99 \(qnav 9.0\).*start a new run"):
        latest_checkpoint(tmp_path)
    torch.save(STATE, tmp_path / CHECKPOINT)  # format 1: the same keys, before the format was recorded
    assert latest_checkpoint(tmp_path)[0]["frames"] == 1024
    save_checkpoint(tmp_path, STATE, NETWORK)
    record, path = latest_checkpoint(tmp_path)
    with pytest.raises(CheckpointError, match=r"trained another network .*hidden: \[8\] there, \[16\] here"):
        check_network(record, path, {**NETWORK, "hidden": [16]})
    check_network(record, path, dict(NETWORK))


def test_a_full_disk_leaves_both_checkpoints_as_they_were(tmp_path, monkeypatch):
    write_two(tmp_path)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}

    def full_disk(obj, file):
        file.write(b"half a checkpoint")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(checkpoint_module.torch, "save", full_disk)
    with pytest.raises(OSError) as error:
        save_checkpoint(tmp_path, {**STATE, "frames": 4096}, NETWORK)
    assert error.value.errno == errno.ENOSPC and f"the last good checkpoint {tmp_path / CHECKPOINT}" in str(error.value)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before  # no partial file, nothing replaced


def tiny_config(*overrides):
    """The tiny run's config, composed and checked in this process as `qnav train` would."""
    schema.register("train")
    with initialize_config_dir(config_dir=schema.CONF_DIR, version_base="1.3"):
        return to_object(compose("train", overrides=[TINY, *KILLED, *overrides]))


@pytest.mark.heavy
def test_a_full_disk_ends_the_run_failed_and_its_last_good_checkpoint_resumes(tmp_path, monkeypatch):
    """ENOSPC while a checkpoint is written, then while the brain is: the run ends FAILED each time with the last
    good checkpoint intact, and resuming it (as `qnav train resume=` does) finishes the run."""
    cfg = tiny_config("algo.total_frames=3072")
    experiment = tracking.setup_experiment(f"sqlite:///{tmp_path / 'db'}", "full-disk")
    run_dir, saves, real_save = tmp_path / "run", [], torch.save

    def second_save_finds_the_disk_full(obj, file, *args, **kwargs):
        saves.append(1)
        if len(saves) == 2:
            file.write(b"the start of a checkpoint")
            raise OSError(errno.ENOSPC, "No space left on device")
        real_save(obj, file, *args, **kwargs)

    with monkeypatch.context() as patch, pytest.raises(OSError, match="no space left on the device writing"):
        patch.setattr(checkpoint_module.torch, "save", second_save_finds_the_disk_full)
        run_training(cfg, run_dir, experiment)
    (run,) = mlflow.search_runs(experiment_ids=[experiment], output_format="list")
    assert run.info.status == "FAILED" and "no space left" in run.data.tags["qnav.error"]
    assert read_checkpoint(run_dir / CHECKPOINT)["frames"] == 1024 and not (run_dir / f"{CHECKPOINT}.tmp").exists()

    def no_room_for_the_brain(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    with monkeypatch.context() as patch, pytest.raises(OSError):
        patch.setattr(brain_module, "save_file", no_room_for_the_brain)
        run_training(cfg, run_dir, experiment, run_id=run.info.run_id)
    assert mlflow.get_run(run.info.run_id).info.status == "FAILED"
    assert read_checkpoint(run_dir / CHECKPOINT)["frames"] == 3072  # trained to the end, then the brain failed
    assert not list((run_dir / "brain").glob("*.safetensors*"))  # no half-written brain

    done = run_training(cfg, run_dir, experiment, run_id=run.info.run_id)
    assert done.run_id == run.info.run_id and done.frames == 3072
    assert mlflow.get_run(run.info.run_id).info.status == "FINISHED"
    steps = [m.step for m in MlflowClient().get_metric_history(run.info.run_id, "train.loss")]
    assert steps and len(steps) == len(set(steps))


def test_a_run_killed_before_its_first_checkpoint_trains_again_from_frame_0_in_the_same_run(tmp_path, run_qnav):
    run_dir = tmp_path / "killed"
    early = ["tracking.experiment=early", "tracking.checkpoint_every=1000000", "algo.total_frames=3072"]
    process = train(run_qnav, f"hydra.run.dir={run_dir}", *early)
    deadline = time.monotonic() + 300
    while not any("collecting in" in log.read_text() for log in run_dir.glob("*.log")):  # its MLflow run is open
        assert process.poll() is None and time.monotonic() < deadline, process.stderr.read()[-3000:]
        time.sleep(0.1)
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    assert not (run_dir / CHECKPOINT).exists()
    mlflow.set_tracking_uri(run_qnav.store)
    (killed,) = mlflow.search_runs(experiment_names=["early"], output_format="list")
    assert killed.info.status == "RUNNING"

    resumed = train(run_qnav, f"resume={run_dir}", f"hydra.run.dir={tmp_path / 'resumed'}", stdout=subprocess.PIPE)
    out, err = resumed.communicate(timeout=600)
    assert resumed.returncode == 0, err[-3000:]
    runs = mlflow.search_runs(experiment_names=["early"], output_format="list")
    (run,) = [r for r in runs if "mlflow.parentRunId" not in r.data.tags]
    assert run.info.run_id == killed.info.run_id and run.info.status == "FINISHED"
    message = f"{run_dir} stopped before its first checkpoint: training again from frame 0 in run {run.info.run_id}"
    assert message in out
    steps = [m.step for m in MlflowClient().get_metric_history(run.info.run_id, "train.loss")]
    assert steps and len(steps) == len(set(steps)) and max(steps) == 3072


def killed_run_dir(tmp_path, checkpoint: bytes | dict | None = None):
    """A run dir as a killed `qnav train` leaves it: its config (and the overrides it was started with)."""
    run_dir = tmp_path / "run"
    (run_dir / ".hydra").mkdir(parents=True)
    OmegaConf.save(OmegaConf.structured(tiny_config("seed=3")), run_dir / "config.yaml")
    OmegaConf.save(OmegaConf.create(["seed=3"]), run_dir / ".hydra" / "overrides.yaml")
    if isinstance(checkpoint, bytes):
        (run_dir / CHECKPOINT).write_bytes(checkpoint)
    elif checkpoint is not None:
        save_checkpoint(run_dir, STATE, checkpoint)
    return run_dir


@pytest.mark.heavy
@pytest.mark.parametrize(
    ("checkpoint", "message"),
    [
        (None, "was stopped before its MLflow run began: start it anew: qnav train seed=3"),
        (b"\x00garbled", "checkpoint.pt: damaged, torch cannot read it"),
        (NETWORK, "checkpoint.pt: trained another network than this run's config (head: None there, 'dueling' here"),
    ],
    ids=["no run", "garbled", "another network"],
)
def test_resume_that_cannot_go_on_says_why_in_one_line(tmp_path, monkeypatch, capsys, checkpoint, message):
    monkeypatch.chdir(tmp_path)
    run_dir = killed_run_dir(tmp_path, checkpoint)
    with pytest.raises(SystemExit) as end:
        qnav.cli.main(["train", f"resume={run_dir}", f"tracking.tracking_uri=sqlite:///{tmp_path / 'db'}"])
    err = capsys.readouterr().err
    own = [line for line in err.splitlines() if line.startswith("qnav: ")]  # below MLflow's store creation lines
    assert end.value.code == 2 and len(own) == 1 and message in own[0] and "Traceback" not in err, err
    assert not (tmp_path / "outputs" / "train").exists()  # the resume's own run dir is not left behind


# ---- heartbeats: a run whose process died is marked KILLED by the next command that opens the store


@pytest.mark.heavy
def test_a_run_that_stopped_beating_is_marked_killed_by_the_next_command_and_by_compare(tmp_path, capsys):
    uri = f"sqlite:///{tmp_path / 'db'}"
    experiment = tracking.setup_experiment(uri, "beats")
    client = MlflowClient()
    old = str(int(time.time() - 2 * tracking.STALE_AFTER_S))
    stale = client.create_run(experiment, tags={tracking.HEARTBEAT: old}).info.run_id
    alive = client.create_run(experiment, tags={tracking.HEARTBEAT: str(int(time.time()))}).info.run_id
    silent = client.create_run(experiment).info.run_id  # no heartbeat (another tool's run): left alone
    tracking.setup_experiment(uri, "another")  # any command opening the store
    assert [client.get_run(r).info.status for r in (stale, alive, silent)] == ["KILLED", "RUNNING", "RUNNING"]
    assert client.get_run(stale).data.tags["qnav.error"].startswith("no heartbeat since")
    assert f"qnav: run {stale} last beat at" in capsys.readouterr().err

    later = client.create_run(experiment, tags={tracking.HEARTBEAT: old}).info.run_id
    qnav.cli.main(["compare", f"tracking.tracking_uri={uri}", "experiments=[beats]", f"hydra.run.dir={tmp_path}/c"])
    assert client.get_run(later).info.status == "KILLED"


@pytest.mark.heavy
def test_a_tracked_run_beats_while_it_runs_and_stops_beating_when_it_ends(tmp_path, monkeypatch):
    experiment = tracking.setup_experiment(f"sqlite:///{tmp_path / 'db'}", "beating")
    beats, real_beat = [], tracking.Heartbeat.beat
    monkeypatch.setattr(tracking, "BEAT_EVERY_S", 0.05)
    monkeypatch.setattr(tracking.Heartbeat, "beat", lambda self: (beats.append(1), real_beat(self)))
    with tracking.tracked_run(experiment_id=experiment) as run:
        time.sleep(1.0)
        assert tracking.HEARTBEAT in mlflow.get_run(run.info.run_id).data.tags
    assert len(beats) >= 3
    count = len(beats)
    time.sleep(0.3)
    assert len(beats) == count and not [t for t in threading.enumerate() if t.name.startswith("heartbeat-")]


# ---- a SQLite store another process holds locked: waited for, retried a bounded number of times, then one line

HOLD_LOCK = (
    "import sqlite3, sys, time; store = sqlite3.connect(sys.argv[1], isolation_level=None); "
    "store.execute('BEGIN EXCLUSIVE'); print('locked', flush=True); time.sleep(float(sys.argv[2]))"
)


def hold_lock(path, seconds) -> subprocess.Popen:
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD_LOCK, str(path), str(seconds)], stdout=subprocess.PIPE, text=True
    )
    assert holder.stdout.readline().strip() == "locked"
    return holder


@pytest.mark.slow  # two waits of SQLite's 20 s busy timeout
def test_a_locked_store_is_waited_for_then_refused_in_one_line(tmp_path, monkeypatch):
    uri = f"sqlite:///{tmp_path / 'db'}"
    tracking.setup_experiment(uri, "first")
    holder, started = hold_lock(tmp_path / "db", 25), time.monotonic()
    assert tracking.setup_experiment(uri, "second")  # the first try outwaits 20 s, the second gets in
    assert time.monotonic() - started >= 20
    holder.wait(timeout=60)

    monkeypatch.setattr(tracking, "LOCK_TRIES", 1)
    holder = hold_lock(tmp_path / "db", 120)
    try:
        with pytest.raises(tracking.StoreLocked) as locked:
            tracking.setup_experiment(uri, "third")
    finally:
        holder.kill()
        holder.wait()
    assert str(locked.value).startswith(f"{uri}: locked by another process") and "\n" not in str(locked.value)


# ---- an MLflow server that goes away mid-run and comes back


def mlflow_server(tmp_path, port) -> subprocess.Popen:
    command = [str(Path(sys.executable).parent / "mlflow"), "server", "--host", "127.0.0.1", "--port", str(port)]
    command += ["--backend-store-uri", f"sqlite:///{tmp_path / 'server.db'}", "--workers", "1"]
    command += ["--default-artifact-root", (tmp_path / "artifacts").as_uri()]
    server = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    assert wait_for(f"http://127.0.0.1:{port}/health", server) == 200
    return server


def checkpointed_frames(run_dir) -> int:
    with contextlib.suppress(FileNotFoundError, CheckpointError):
        return read_checkpoint(run_dir / CHECKPOINT)["frames"]
    return 0


@pytest.mark.slow  # a real `mlflow server`, stopped while the run trains and started again: a few minutes
def test_a_run_whose_mlflow_server_goes_away_trains_on_and_catches_up(tmp_path, run_qnav):
    port, run_dir = free_port(), tmp_path / "run"
    base = f"http://127.0.0.1:{port}"
    server = mlflow_server(tmp_path, port)
    retries = {"MLFLOW_HTTP_REQUEST_MAX_RETRIES": "6", "MLFLOW_HTTP_REQUEST_BACKOFF_FACTOR": "1"}  # about 1 min
    overrides = [TINY, *KILLED, f"tracking.tracking_uri={base}", f"hydra.run.dir={run_dir}", "tracking.experiment=away"]
    log = tmp_path / "train.err"  # MLflow warns on every retry: a file, not a pipe that could fill and block it
    process = run_qnav.start("train", *overrides, env=retries, stdout=subprocess.DEVNULL, stderr=log.open("w"))
    try:
        deadline = time.monotonic() + 300
        while checkpointed_frames(run_dir) == 0:  # training, logging to the server
            assert process.poll() is None and time.monotonic() < deadline, log.read_text()[-3000:]
            time.sleep(0.2)
        server.terminate()
        server.wait(timeout=30)
        away_at = checkpointed_frames(run_dir)
        while checkpointed_frames(run_dir) < away_at + 2048:  # it trains and checkpoints on without the server
            assert process.poll() is None and time.monotonic() < deadline, log.read_text()[-3000:]
            time.sleep(0.2)
        server = mlflow_server(tmp_path, port)
        assert process.wait(timeout=600) == 0, log.read_text()[-3000:]
    finally:
        if process.poll() is None:
            process.kill()
        server.terminate()
        server.wait(timeout=30)
    server = mlflow_server(tmp_path, port)
    try:
        mlflow.set_tracking_uri(base)
        (run,) = [
            r
            for r in mlflow.search_runs(experiment_names=["away"], output_format="list")
            if r.data.tags.get("mlflow.parentRunId") is None
        ]
        assert run.info.status == "FINISHED"
        logged = sorted(m.step for m in MlflowClient().get_metric_history(run.info.run_id, "train.reward_per_step"))
        curve = pd.read_csv(run_dir / "learning_curves.csv")
        assert logged == sorted(curve["frames"]), "every logged row reached the server, once"
    finally:
        server.terminate()
        server.wait(timeout=30)

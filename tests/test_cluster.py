"""Sweeps and tuning on a real SLURM cluster (started here, `tests/slurm_cluster.py`), tracked by an MLflow server.

Every check reads the server through its REST API, as a user's browser or script would. `make test-cluster`
(and CI) runs these; the default `make test` leaves them out (marker `cluster`).
"""

import os
import signal
import subprocess
import sys
import time
import urllib.error
from pathlib import Path

import pytest
from helpers.cli import TINY_TRIAL
from slurm_cluster import Cluster, missing

pytestmark = pytest.mark.cluster

TINY = ["debug=tiny"]  # conf/debug/tiny.yaml: what is tested is the cluster's side, not learning; each job starts
# its collector process (the default collector.workers=1) on its node
SLURM = ["hydra/launcher=slurm", "hydra.launcher.cpus_per_task=1", "hydra.launcher.mem_gb=2"]


@pytest.fixture(scope="module")
def cluster():
    reason = missing()
    if reason:
        pytest.fail(f"cannot start the test cluster: {reason}")
    started = Cluster().start()
    try:
        yield started
    finally:
        started.stop()
    assert not started.pids  # every process it started is gone


def experiment_id(cluster: Cluster, name: str) -> str:
    return cluster.api("experiments/get-by-name", experiment_name=name)["experiment"]["experiment_id"]


def tags(run: dict) -> dict[str, str]:
    return {t["key"]: t["value"] for t in run["data"].get("tags", [])}


def metrics(run: dict) -> dict[str, float]:
    return {m["key"]: m["value"] for m in run["data"].get("metrics", [])}


def sweep_runs(cluster: Cluster, experiment: str) -> tuple[dict, list[dict]]:
    """The experiment's one parent run and its children, oldest first."""
    runs = cluster.search_runs([experiment_id(cluster, experiment)])
    (parent,) = [r for r in runs if tags(r).get("qnav.command") == "sweep"]
    children = [r for r in runs if tags(r).get("mlflow.parentRunId") == parent["info"]["run_id"]]
    return parent, sorted(children, key=lambda r: int(tags(r)["qnav.job"]))


def artifacts(cluster: Cluster, run: dict, path: str = "") -> set[str]:
    listing = cluster.api("artifacts/list", run_id=run["info"]["run_id"], **({"path": path} if path else {}))
    return {f["path"] for f in listing.get("files", [])}


def jobs(cluster: Cluster) -> dict[str, str]:
    """Every job the controller holds (running or recently ended): id -> state."""
    out = cluster.slurm("squeue", "--states=all", "-h", "--format=%i %T").stdout
    return dict(line.split() for line in out.splitlines())


def test_a_training_sweep_runs_as_slurm_jobs_under_one_parent_run(cluster, tmp_path):
    before = jobs(cluster)
    done = cluster.qnav("train", "-m", "+sweep=seeds", *SLURM, *TINY, "tracking.experiment=c-train", cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "sacct" not in done.stdout + done.stderr  # no warning on every poll
    assert done.stderr.count("COMPLETED") == 3  # a line per job as it ends
    new = {k: v for k, v in jobs(cluster).items() if k not in before}
    assert sorted(new.values()) == ["COMPLETED"] * 3  # three SLURM jobs ran them

    parent, children = sweep_runs(cluster, "c-train")
    assert parent["info"]["status"] == "FINISHED"
    assert [r["info"]["status"] for r in children] == ["FINISHED"] * 3
    assert [tags(r)["qnav.job_overrides"] for r in children] == ["seed=0", "seed=1", "seed=2"]
    for run in children:
        assert {"reward_per_step", "contacts_per_1k", "collision_index_mean"} <= set(metrics(run))
        assert {"brain/brain.json", "brain/brain.safetensors"} <= artifacts(cluster, run, "brain")
    assert {"sweep_summary.csv", "sweep_recipes.md"} <= artifacts(cluster, parent)
    assert metrics(parent)["jobs"] == 3 and "best.reward_per_step" in metrics(parent)


def test_an_evaluation_sweep_runs_through_slurm(cluster, tmp_path):
    args = ["brain=pretrained:dynamic", "scenario.n_obstacles=10,40", "num_envs=4", "steps=50", "seeds=[0]"]
    args += ["record_steps=40", "gif_every=20", "progress=false", "tracking.experiment=c-eval"]
    done = cluster.qnav("evaluate", "-m", *SLURM, *args, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    parent, children = sweep_runs(cluster, "c-eval")
    assert parent["info"]["status"] == "FINISHED"
    assert [r["info"]["status"] for r in children] == ["FINISHED"] * 2
    for run in children:
        assert {"collision_index_mean", "safety_rate", "targets_per_1k"} <= set(metrics(run))
        assert {"summary.md", "episode.gif"} <= artifacts(cluster, run)


def test_an_invalid_job_stops_the_sweep_before_anything_is_submitted(cluster, tmp_path):
    before = jobs(cluster)
    done = cluster.qnav("train", "-m", *SLURM, *TINY, "algo.gamma=0.9,1.5", "tracking.experiment=c-bad", cwd=tmp_path)
    assert done.returncode == 2
    assert "sweep job #1" in done.stderr and "gamma" in done.stderr and "Traceback" not in done.stderr
    assert jobs(cluster) == before  # nothing reached SLURM
    with pytest.raises(urllib.error.HTTPError, match="404"):  # nor MLflow
        experiment_id(cluster, "c-bad")


def test_a_cancelled_or_killed_job_ends_its_run_and_the_parent_says_so(cluster, tmp_path):
    """Job #0 completes; #1 is `scancel`ed (SIGTERM: qnav ends its run KILLED); #2's process is SIGKILLed on the
    node, as by the memory limit (the launcher ends its run FAILED). The sweep waits for all three."""
    long = [*TINY, "algo.total_frames=2048,3000000,3000000"]
    command = [sys.executable, "-m", "qnav.cli", "train", "-m", *SLURM, *long, "tracking.experiment=c-fault"]
    sweep = subprocess.Popen(command, cwd=tmp_path, env=cluster.env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline:  # until #1 and #2 train (their runs exist)
            if os.path.exists(tmp_path / "outputs"):
                try:
                    _, children = sweep_runs(cluster, "c-fault")
                except (KeyError, ValueError):
                    children = []
                running = {tags(r)["qnav.job"] for r in children if r["info"]["status"] == "RUNNING"}
                if {"1", "2"} <= running:
                    break
            time.sleep(1)
        else:
            pytest.fail("jobs #1 and #2 never started")
        array = next(k for k in jobs(cluster) if k.endswith("_2") and jobs(cluster)[k] == "RUNNING").split("_")[0]
        assert cluster.slurm("scancel", f"{array}_1").returncode == 0
        task = cluster.slurm("squeue", "-h", f"--jobs={array}_2", "--format=%A").stdout.strip()  # its own job id
        listed = cluster.slurm("scontrol", "listpids", task).stdout.splitlines()[1:]
        for pid in {int(line.split()[0]) for line in listed if line.strip()}:
            cmdline = Path(f"/proc/{pid}/cmdline")
            if cmdline.exists() and b"submitit" in cmdline.read_bytes():  # the job's Python process, not slurmstepd
                os.kill(pid, signal.SIGKILL)
        out, err = sweep.communicate(timeout=300)
    finally:
        if sweep.poll() is None:
            sweep.kill()
    err = err.decode()
    assert sweep.returncode == 1, err[-3000:]
    assert "sweep job #1" in err and "sweep job #2" in err and "did not complete" in err
    parent, children = sweep_runs(cluster, "c-fault")
    assert [r["info"]["status"] for r in children] == ["FINISHED", "KILLED", "FAILED"]
    assert tags(children[1])["qnav.error"] == "interrupted (SIGTERM)"
    assert tags(children[2])["qnav.error"].startswith(f"SLURM job {array}_2 ended")
    assert parent["info"]["status"] == "FAILED" and tags(parent)["qnav.failed_jobs"] == "#1 #2"
    assert "sweep_summary.csv" in artifacts(cluster, parent)


def test_tune_workers_as_slurm_jobs_share_one_study(cluster, tmp_path):
    """Two workers, each a SLURM job, on Optuna's journal file: the study's trials, each a child of its parent."""
    train = ",".join(f"'{o}'" for o in TINY_TRIAL)  # the space's 1M frames otherwise: ten minutes a trial
    args = ["tune", "-m", *SLURM, "worker=range(2)", "n_trials=4", "interim_every=0", f"train=[{train}]"]
    args += [f"storage=journal:{tmp_path / 'study.journal'}", "tracking.experiment=c-tune", "progress=false"]
    done = cluster.qnav(*args, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stderr.count("COMPLETED") == 2 and "sacct" not in done.stdout + done.stderr
    runs = cluster.search_runs([experiment_id(cluster, "c-tune")])
    (parent,) = [r for r in runs if tags(r).get("qnav.sweep_command") == "tune"]
    children = [r for r in runs if tags(r).get("mlflow.parentRunId") == parent["info"]["run_id"]]
    assert parent["info"]["status"] == "FINISHED"
    assert sorted(int(tags(r)["qnav.trial"]) for r in children) == [0, 1, 2, 3]
    assert all(r["info"]["status"] == "FINISHED" and "objective" in metrics(r) for r in children)
    assert {"trials.csv", "study_history.png"} <= artifacts(cluster, parent)

"""Sweeps: sweeps/ definitions, launchers (joblib, submitit_local), parent and child runs, `qnav tune`,
`qnav compare sweep=`, and MLflow over HTTP (a real `mlflow server`, the REST API the UI reads)."""

import json
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import mlflow
import pandas as pd
import pytest
from helpers.cli import EVALUATE_TINY, TINY, TINY_TRIAL
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from qnav.cli import schema
from qnav.cli.sweep import SweepCallback, check_jobs
from qnav.tracking import HEARTBEAT

CONF = Path(schema.CONF_DIR)
SWEEPS = sorted(p.stem for p in schema.SWEEPS_DIR.glob("*.yaml"))
EVAL_TINY = ["policy=random", *EVALUATE_TINY]
COLLECTOR_STARTED = "collecting in 1 process(es) beside the learner"  # the default collector.workers=1, logged


def store(tmp_path):
    return f"sqlite:///{tmp_path / 'mlflow.db'}"


def all_runs(uri):
    mlflow.set_tracking_uri(uri)
    return mlflow.search_runs(search_all_experiments=True, output_format="list")


def split(runs):
    (parent,) = [r for r in runs if r.data.tags.get("qnav.command") == "sweep"]
    children = [r for r in runs if r.data.tags.get("mlflow.parentRunId") == parent.info.run_id]
    return parent, children


@pytest.mark.heavy
@pytest.mark.parametrize("name", SWEEPS)
def test_every_sweep_composes_and_expands_to_valid_jobs(name):
    command = "evaluate" if name in ("brain_robustness", "dwa_goal") else "train"
    schema.register(command)
    with initialize_config_dir(config_dir=schema.CONF_DIR, version_base="1.3"):
        cfg = compose(command, overrides=[f"+sweep={name}"], return_hydra_config=True)
        assert cfg.hydra.sweeper.params, "a sweep file sets hydra.sweeper.params"
        jobs = check_jobs(cfg, command)
    expected = 1
    for values in cfg.hydra.sweeper.params.values():
        expected *= len(str(values).split(","))
    assert jobs == expected >= 3  # a sweep compares (seeds: the fewest that give a t interval its meaning)
    first_line = (schema.SWEEPS_DIR / f"{name}.yaml").read_text().splitlines()[:2]
    assert first_line[0] == "# @package _global_" and first_line[1].startswith("# ") and "?" in first_line[1]


def test_a_bad_job_stops_the_sweep_before_anything_runs(tmp_path, run_qnav):
    result = run_qnav(
        "evaluate", "-m", *EVAL_TINY, "scenario.n_obstacles=10,-3", f"tracking.tracking_uri={run_qnav.store}"
    )
    assert result.returncode == 2
    assert "sweep job #1" in result.stderr and "n_obstacles: must be >= 0, got -3" in result.stderr
    assert not (tmp_path / "mlflow.db").exists() and not (tmp_path / "outputs" / "multirun").exists()


@pytest.mark.parametrize(
    "setting", ["backend=threading", "backend=multiprocessing", "prefer=threads", "require=sharedmem"]
)
def test_a_joblib_setting_hydra_would_not_honour_is_refused_before_the_sweep_starts(setting, tmp_path, capsys):
    """Hydra's joblib launcher runs every job in a loky process whatever `backend` or `prefer` say (and fails on
    `require=sharedmem`): each is one line naming the setting, exit code 2, before any store or run exists."""
    schema.register("train")
    overrides = ["hydra/launcher=joblib", f"hydra.launcher.{setting}", f"tracking.tracking_uri={store(tmp_path)}"]
    with initialize_config_dir(config_dir=schema.CONF_DIR, version_base="1.3"):
        cfg = compose("train", overrides=overrides, return_hydra_config=True)
    with pytest.raises(SystemExit) as end:
        SweepCallback("train").on_multirun_start(cfg, "train")
    err = capsys.readouterr().err
    assert end.value.code == 2
    assert err.startswith(f"qnav: hydra.launcher.{setting}: ") and err.count("\n") == 1, err
    assert f"drop hydra.launcher.{setting.partition('=')[0]}" in err
    assert list(tmp_path.iterdir()) == []


def test_tune_workers_refuse_the_same_joblib_settings(tmp_path, capsys):
    from qnav.cli.tune import StudyCallback

    schema.register("tune")
    overrides = ["space=dqn_dynamic", "hydra/launcher=joblib", "hydra.launcher.backend=threading"]
    with initialize_config_dir(config_dir=schema.CONF_DIR, version_base="1.3"):
        cfg = compose(
            "tune", overrides=[*overrides, f"tracking.tracking_uri={store(tmp_path)}"], return_hydra_config=True
        )
    with pytest.raises(SystemExit) as end:
        StudyCallback().on_multirun_start(cfg)
    assert end.value.code == 2 and capsys.readouterr().err.startswith("qnav: hydra.launcher.backend=threading: ")
    assert list(tmp_path.iterdir()) == []


def test_a_basic_multirun_trains_every_job_with_the_default_collector_process(tmp_path, run_qnav):
    assert "workers" not in OmegaConf.load(CONF / "debug" / "tiny.yaml").collector  # the default process layout
    result = run_qnav(
        "train",
        "-m",
        TINY,
        "seed=0,1",
        f"tracking.tracking_uri={run_qnav.store}",
        f"hydra.sweep.dir={tmp_path / 'sweep'}",
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert (result.stdout + result.stderr).count(COLLECTOR_STARTED) == 2
    parent, children = split(all_runs(run_qnav.store))
    assert parent.info.status == "FINISHED" and [c.info.status for c in children] == ["FINISHED"] * 2
    assert all(HEARTBEAT in r.data.tags for r in [parent, *children])  # each beat while its process ran it


def test_joblib_sweep_of_four_training_jobs_folds_under_one_parent(tmp_path, run_qnav):
    """The README's sweep path: loky processes, each job's collector process beside it (default settings)."""
    result = run_qnav(
        "train",
        "-m",
        TINY,
        "algo.gamma=0.9,0.99",
        "seed=0,1",
        "hydra/launcher=joblib",
        "hydra.launcher.n_jobs=2",
        f"tracking.tracking_uri={run_qnav.store}",
        f"hydra.sweep.dir={tmp_path / 'sweep'}",
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert (result.stdout + result.stderr).count(COLLECTOR_STARTED) == 4
    runs = all_runs(run_qnav.store)
    parent, children = split(runs)
    sweep_id = parent.data.tags["qnav.sweep_id"]
    assert len(children) == 4 and parent.info.status == "FINISHED"
    assert {c.data.tags["qnav.sweep_id"] for c in children} == {sweep_id}
    assert {c.info.experiment_id for c in children} == {parent.info.experiment_id}
    assert sorted(c.data.tags["qnav.job_overrides"] for c in children) == [
        "algo.gamma=0.9 seed=0",
        "algo.gamma=0.9 seed=1",
        "algo.gamma=0.99 seed=0",
        "algo.gamma=0.99 seed=1",
    ]
    assert sorted(c.data.params["algo.gamma"] for c in children) == ["0.9", "0.9", "0.99", "0.99"]
    assert all(c.info.status == "FINISHED" and "targets_per_1k" in c.data.metrics for c in children)
    assert parent.data.params["sweep.algo.gamma"] == "0.9,0.99" and parent.data.params["sweep.seed"] == "0,1"
    # the summary: a table of the jobs, the recipes pooled over seeds, charts, the best recipe's figures
    summary = pd.read_csv(tmp_path / "sweep" / "sweep_summary.csv")
    assert len(summary) == 4 and {"reward_per_step", "contacts_per_1k", "job"} <= set(summary.columns)
    recipes = pd.read_csv(tmp_path / "sweep" / "sweep_recipes.csv")
    assert sorted(recipes["recipe"]) == ["gamma=0.9", "gamma=0.99"] and (recipes["runs"] == 2).all()
    means = summary.assign(g=summary["qnav.job_overrides"].str.split().str[0]).groupby("g")["reward_per_step"]
    best = means.mean().idxmax()
    assert parent.data.tags["qnav.best_recipe"] == best.removeprefix("algo.")
    assert parent.data.metrics["best.reward_per_step"] == pytest.approx(means.mean()[best])
    assert parent.data.metrics["best.reward_per_step_n"] == 2
    sd = means.std()[best]
    assert parent.data.metrics["best.reward_per_step_ci95"] == pytest.approx(12.706 * sd / 2**0.5, rel=1e-3)
    artifacts = {a.path for a in mlflow.MlflowClient().list_artifacts(parent.info.run_id)}
    assert {"sweep_summary.csv", "sweep_summary.md", "sweep_summary.png", "sweep_recipes.md"} <= artifacts
    # the end-of-training evaluations are grandchildren: under their job, not under the sweep
    grandchildren = [r for r in runs if r.data.tags.get("mlflow.parentRunId") in {c.info.run_id for c in children}]
    assert len(grandchildren) == 4

    compare = run_qnav(
        "compare",
        f"sweep={sweep_id}",
        f"tracking.tracking_uri={run_qnav.store}",
        f"hydra.run.dir={tmp_path / 'cmp'}",
    )
    assert compare.returncode == 0, compare.stderr[-2000:]
    table = pd.read_csv(tmp_path / "cmp" / "comparison.csv")
    assert sorted(table["run_id"]) == sorted(c.info.run_id for c in children)  # the jobs, not the parent
    assert "algo.gamma=0.99 seed=1" in compare.stdout
    pooled = pd.read_csv(tmp_path / "cmp" / "comparison_pooled.csv")  # compare pools the same jobs by params
    assert sorted(pooled["recipe"]) == ["algo.gamma=0.9", "algo.gamma=0.99"] and (pooled["runs"] == 2).all()


@pytest.mark.slow  # submitit subprocesses; the joblib sweep above covers the launcher path by default
def test_submitit_local_sweep_with_a_sweep_file(tmp_path, run_qnav):
    params = "hydra.sweeper.params={scenario.n_obstacles: '10,25', scenario.object_speed: '0,2.5'}"
    result = run_qnav(
        "evaluate",
        "-m",
        "+sweep=brain_robustness",
        params,
        *EVAL_TINY,
        "hydra/launcher=submitit_local",
        f"tracking.tracking_uri={run_qnav.store}",
        f"hydra.sweep.dir={tmp_path / 'sweep'}",
    )
    assert result.returncode == 0, result.stderr[-3000:]
    parent, children = split(all_runs(run_qnav.store))
    assert len(children) == 4 and parent.info.status == "FINISHED"
    assert parent.data.tags["qnav.sweep_id"].startswith("brain_robustness-")
    assert {c.data.params["scenario.n_obstacles"] for c in children} == {"10", "25"}
    assert all(c.data.tags["qnav.command"] == "evaluate" and "collision_index_mean" in c.data.metrics for c in children)
    # the sweep file ranks jobs by fewest contacts
    best = min(children, key=lambda c: c.data.metrics["contacts_per_1k"])
    assert parent.data.metrics["best.contacts_per_1k"] == best.data.metrics["contacts_per_1k"]
    assert list((tmp_path / "sweep" / ".submitit").iterdir()), "jobs ran through submitit"


@pytest.mark.slow  # submitit subprocesses, each starting its collector process
def test_submitit_local_training_sweep_with_the_default_collector(tmp_path, run_qnav):
    result = run_qnav(
        "train",
        "-m",
        TINY,
        "seed=0,1",
        "hydra/launcher=submitit_local",
        f"tracking.tracking_uri={run_qnav.store}",
        f"hydra.sweep.dir={tmp_path / 'sweep'}",
    )
    assert result.returncode == 0, result.stderr[-3000:]
    parent, children = split(all_runs(run_qnav.store))
    assert parent.info.status == "FINISHED" and [c.info.status for c in children] == ["FINISHED"] * 2
    logs = "".join(p.read_text() for p in (tmp_path / "sweep" / ".submitit").rglob("*_log.*"))
    assert logs.count(COLLECTOR_STARTED) == 2  # each job's own log: it trained with a collector process


@pytest.mark.slow  # three trials and a resume: over two minutes (make test-cluster runs `qnav tune` by default)
def test_tune_runs_trials_as_child_runs_prunes_and_resumes(tmp_path, run_qnav):
    train = ",".join(f"'{o}'" for o in [*TINY_TRIAL, "eval.interim_envs=4", "eval.interim_steps=40"])
    args = [
        "tune",
        "interim_every=1024",
        "pruner.n_startup_trials=1",
        f"train=[{train}]",
        f"storage=sqlite:///{tmp_path / 'optuna.db'}",
        f"tracking.tracking_uri={run_qnav.store}",
    ]
    result = run_qnav(*args, "n_trials=3", f"hydra.run.dir={tmp_path / 'tune'}")
    assert result.returncode == 0, result.stderr[-3000:]
    parent, children = split(all_runs(run_qnav.store))
    assert len(children) == 3 and parent.data.tags["qnav.sweep_id"] == "tune-dqn_dynamic"
    trials = pd.read_csv(tmp_path / "tune" / "trials.csv")
    assert list(trials["number"]) == [0, 1, 2] and set(trials["state"]) <= {"COMPLETE", "PRUNED"}
    for child in children:
        state = child.data.tags["qnav.trial_state"]
        row = trials[trials["number"] == int(child.data.tags["qnav.trial"])].iloc[0]
        assert state == row["state"].lower()
        assert child.data.params["algo.gamma"] == str(row["algo.gamma"])
        assert child.data.params["eval.seeds"] == "[100, 101, 102]"  # scored on seeds no report uses
        assert "interim.targets_per_1k" in child.data.metrics  # what the pruner judged
        if state == "complete":
            figures = child.data.metrics
            assert figures["objective"] == pytest.approx(figures["targets_per_1k"] - 2 * figures["contacts_per_1k"])
            assert figures["objective"] == pytest.approx(row["value"])
        else:
            assert child.info.status == "KILLED"
    assert {"trials.csv", "study_history.png", "sweep_summary.csv"} <= {
        a.path for a in mlflow.MlflowClient().list_artifacts(parent.info.run_id)
    }
    # a rerun with more trials resumes the same study and parent run
    again = run_qnav(*args, "n_trials=4", f"hydra.run.dir={tmp_path / 'tune2'}")
    assert again.returncode == 0, again.stderr[-3000:]
    assert "3 trials done, 1 to run" in again.stdout
    parent2, children2 = split(all_runs(run_qnav.store))
    assert parent2.info.run_id == parent.info.run_id and len(children2) == 4
    assert len(pd.read_csv(tmp_path / "tune2" / "trials.csv")) == 4


@pytest.mark.slow  # two workers' trials: about a minute and a half (the cluster test runs them as SLURM jobs)
def test_tune_workers_share_one_study_on_a_journal_file(tmp_path, run_qnav):
    """Two workers as joblib jobs: one study, its n_trials (not more), every trial a child of one parent run."""
    train = ",".join(f"'{o}'" for o in TINY_TRIAL)
    args = ["tune", "-m", "hydra/launcher=joblib", "worker=range(2)", "n_trials=4", "interim_every=0"]
    args += [f"train=[{train}]", f"tracking.tracking_uri={run_qnav.store}", f"hydra.sweep.dir={tmp_path / 'tune'}"]
    refused = run_qnav(*args, f"storage=sqlite:///{tmp_path / 'optuna.db'}")
    assert refused.returncode == 2 and "SQLite file takes one writer" in refused.stderr
    assert "Traceback" not in refused.stderr and not all_runs(run_qnav.store)

    result = run_qnav(*args, f"storage=journal:{tmp_path / 'study.journal'}")
    assert result.returncode == 0, result.stderr[-3000:]
    assert "2 workers share it" in result.stdout
    parent, children = split(all_runs(run_qnav.store))
    assert parent.info.status == "FINISHED" and len(children) == 4
    assert sorted(int(c.data.tags["qnav.trial"]) for c in children) == [0, 1, 2, 3]
    assert {c.data.tags["qnav.trial_state"] for c in children} == {"complete"}
    trials = pd.read_csv(tmp_path / "tune" / "trials.csv")
    assert len(trials) == 4 and set(trials["state"]) == {"COMPLETE"}
    ran = {w.name: len(list(w.glob("trial_*"))) for w in (tmp_path / "tune").glob("worker_*")}
    assert sorted(ran) == ["worker_0", "worker_1"] and sum(ran.values()) == 4 and min(ran.values()) >= 1


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(url, process, timeout=90):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert process.poll() is None, process.stdout.read() if process.stdout else "server exited"
        try:
            with urllib.request.urlopen(url, timeout=2) as response:
                return response.status
        except OSError:
            time.sleep(0.5)
    raise AssertionError(f"{url} did not answer in {timeout} s")


def rest(base, endpoint, body=None, query=""):
    """MLflow's REST API: POST `body` as JSON, or GET with `query`."""
    url = f"{base}/api/2.0/mlflow/{endpoint}" + (f"?{query}" if query else "")
    data = json.dumps(body).encode() if body is not None else None
    request = urllib.request.Request(url, data, {"Content-Type": "application/json"})
    with urllib.request.urlopen(request, timeout=10) as response:
        return json.loads(response.read())


@pytest.mark.slow  # a server and its REST API (make test-cluster reads every figure through one)
def test_a_run_reaches_a_real_mlflow_server_and_comes_back_through_its_rest_api(tmp_path, run_qnav):
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    server = subprocess.Popen(
        [
            *(str(Path(sys.executable).parent / "mlflow"), "server"),
            *("--backend-store-uri", run_qnav.store, "--default-artifact-root", (tmp_path / "art").as_uri()),
            *("--host", "127.0.0.1", "--port", str(port), "--workers", "1"),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        assert wait_for(f"{base}/health", server) == 200
        result = run_qnav("evaluate", *EVAL_TINY, f"hydra.run.dir={tmp_path / 'ev'}", env={"MLFLOW_TRACKING_URI": base})
        assert result.returncode == 0, result.stderr[-3000:]
        (experiment,) = rest(base, "experiments/search", {"max_results": 10, "filter": "name = 'qnav-dynamic'"})[
            "experiments"
        ]
        tags = {t["key"]: t["value"] for t in experiment["tags"]}
        assert tags["mlflow.experimentKind"] == "custom_model_development"
        (run,) = rest(base, "runs/search", {"experiment_ids": [experiment["experiment_id"]]})["runs"]
        metrics = {m["key"]: m["value"] for m in run["data"]["metrics"]}
        assert run["info"]["run_name"] == "eval-random-dynamic" and 0 <= metrics["safety_rate"] <= 1
        listing = rest(base, "artifacts/list", query=f"run_id={run['info']['run_id']}")
        assert {"steps.parquet", "fig5_clearance.png"} <= {f["path"] for f in listing["files"]}
        # `qnav ui` against this server starts nothing and prints the runs table's URL
        ui = run_qnav("ui", env={"MLFLOW_TRACKING_URI": base})
        assert f"{base}/#/experiments/{experiment['experiment_id']}/runs" in ui.stdout
    finally:
        server.terminate()
        server.wait(timeout=20)


@pytest.mark.slow  # an MLflow server start-up of its own; the REST test above covers `qnav ui` over HTTP
def test_qnav_ui_serves_the_projects_store_and_prints_the_runs_url(tmp_path, run_qnav):
    mlflow.set_tracking_uri(run_qnav.store)
    from qnav import tracking

    experiment = tracking.setup_experiment(run_qnav.store, "qnav-stationary")
    port = free_port()
    ui = run_qnav.start(
        "ui",
        f"port={port}",
        f"tracking.tracking_uri={run_qnav.store}",
        f"hydra.run.dir={tmp_path / 'ui'}",
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
    )
    try:
        line = ui.stdout.readline()
        while line and "MLflow UI:" not in line:
            line = ui.stdout.readline()
        assert f"http://127.0.0.1:{port}/#/experiments/{experiment}/runs" in line
        assert wait_for(f"http://127.0.0.1:{port}/", ui) == 200
        found = rest(f"http://127.0.0.1:{port}", "experiments/get", query=f"experiment_id={experiment}")
        assert found["experiment"]["name"] == "qnav-stationary"
    finally:
        ui.terminate()
        ui.wait(timeout=20)
    with socket.socket() as probe:
        assert probe.connect_ex(("127.0.0.1", port)) != 0, "the server stops with qnav ui"


@pytest.mark.slow  # 16 processes on 2 cores: about three minutes
def test_sixteen_parallel_jobs_on_a_fresh_store_all_finish_under_one_parent(tmp_path, run_qnav):
    result = run_qnav(
        "evaluate",
        "-m",
        *EVAL_TINY,
        "scenario.n_obstacles=5,10,15,20",
        "scenario.object_speed=0,1,2,3",
        "hydra/launcher=joblib",
        "hydra.launcher.n_jobs=16",
        f"tracking.tracking_uri={run_qnav.store}",
        f"hydra.sweep.dir={tmp_path / 'sweep'}",
        timeout=900,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    parent, children = split(all_runs(run_qnav.store))
    assert parent.info.status == "FINISHED" and len(children) == 16
    assert all(c.info.status == "FINISHED" and "contacts_per_1k" in c.data.metrics for c in children)
    assert len({c.data.tags["qnav.job_overrides"] for c in children}) == 16

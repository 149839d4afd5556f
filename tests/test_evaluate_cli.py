"""`qnav evaluate` end to end: an MLflow run with the figures, the tables and the pictures."""

import subprocess
import sys

import mlflow
import pytest

from qnav.agents.brain import save_brain
from qnav.agents.config import NetworkConfig
from qnav.agents.networks import QNetwork
from qnav.sim import make_scenario

TINY = ["num_envs=4", "steps=120", "seeds=[0,1]", "record_steps=120", "gif_every=20", "scenario.max_steps=150"]


def evaluate_cli(tmp_path, *overrides):
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    args = [
        sys.executable,
        "-m",
        "qnav.cli",
        "evaluate",
        *TINY,
        f"tracking.tracking_uri={uri}",
        f"hydra.run.dir={tmp_path / 'run'}",
        *overrides,
    ]
    return subprocess.run(args, capture_output=True, text=True, timeout=300), uri


def test_evaluate_a_brain_logs_figures_tables_and_pictures(tmp_path):
    save_brain(tmp_path / "brain", QNetwork(NetworkConfig(), 152), make_scenario("dynamic"))
    result, uri = evaluate_cli(tmp_path, f"brain={tmp_path / 'brain'}", "scenario=stationary")
    assert result.returncode == 0, result.stderr[-3000:]
    assert "| collision_index_mean |" in result.stdout
    mlflow.set_tracking_uri(uri)
    (run,) = mlflow.search_runs(experiment_names=["qnav-stationary"], output_format="list")
    for key in (
        "targets_per_1k",
        "contacts_per_1k",
        "collision_index_mean",
        "collision_index_p95",
        "collision_index_violation_rate",
        "safety_rate",
        "min_clearance",
        "targets_per_1k_ci95",
        "targets_per_1k_n",
        "robot_ticks",
    ):
        assert key in run.data.metrics, key
    assert "min_clearance_ci95" not in run.data.metrics  # an extreme: the smallest seen, no interval
    assert run.data.tags["qnav.policy"] == "brain"
    names = {a.path for a in mlflow.MlflowClient().list_artifacts(run.info.run_id)}
    assert {
        "steps.parquet",
        "episodes.csv",
        "seeds.csv",
        "summary.md",
        "fig5_clearance.png",
        "trajectory.png",
        "episode.gif",
    } <= names


@pytest.mark.parametrize("policy", ["greedy", "potential_field"])
def test_evaluate_a_baseline(tmp_path, policy):
    result, _ = evaluate_cli(tmp_path, f"policy={policy}", "scenario.n_obstacles=40", "scenario.object_speed=4")
    assert result.returncode == 0, result.stderr[-3000:]


def test_a_brain_that_does_not_match_the_scenario_is_refused(tmp_path):
    save_brain(tmp_path / "brain", QNetwork(NetworkConfig(), 152), make_scenario("dynamic"))
    result, _ = evaluate_cli(tmp_path, f"brain={tmp_path / 'brain'}", "scenario.sensor.n_rays=16")
    assert result.returncode == 2 and "n_rays: brain 30 vs scenario 16" in result.stderr
    assert not (tmp_path / "mlflow.db").exists()


def test_missing_brain_and_unknown_policy(tmp_path):
    result, _ = evaluate_cli(tmp_path)
    assert result.returncode == 2 and "policy=brain needs brain=" in result.stderr
    result, _ = evaluate_cli(tmp_path, "policy=wander")
    assert result.returncode == 2 and "unknown policy 'wander'" in result.stderr

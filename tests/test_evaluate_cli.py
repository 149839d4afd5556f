"""`qnav evaluate` end to end: an MLflow run with the figures, the tables and the pictures."""

import mlflow
import pytest
from helpers.cli import EVALUATE_TINY

from qnav.agents.brain import save_brain
from qnav.agents.config import NetworkConfig
from qnav.agents.networks import QNetwork
from qnav.sim import make_scenario


def evaluate(run_qnav, *overrides):
    return run_qnav(
        "evaluate", *EVALUATE_TINY, f"tracking.tracking_uri={run_qnav.store}", "hydra.run.dir=run", *overrides
    )


def test_evaluate_a_brain_logs_figures_tables_and_pictures(tmp_path, run_qnav):
    save_brain(tmp_path / "brain", QNetwork(NetworkConfig(), 152), make_scenario("dynamic"))
    result = evaluate(run_qnav, f"brain={tmp_path / 'brain'}", "scenario=stationary")
    assert result.returncode == 0, result.stderr[-3000:]
    assert "| collision_index_mean |" in result.stdout
    mlflow.set_tracking_uri(run_qnav.store)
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
def test_evaluate_a_baseline(tmp_path, policy, run_qnav):
    result = evaluate(run_qnav, f"policy={policy}", "scenario.n_obstacles=40", "scenario.object_speed=4")
    assert result.returncode == 0, result.stderr[-3000:]


def test_a_brain_that_does_not_match_the_scenario_is_refused(tmp_path, run_qnav):
    save_brain(tmp_path / "brain", QNetwork(NetworkConfig(), 152), make_scenario("dynamic"))
    result = evaluate(run_qnav, f"brain={tmp_path / 'brain'}", "scenario.sensor.n_rays=16")
    assert result.returncode == 2 and "n_rays: brain 30 vs scenario 16" in result.stderr
    assert not (tmp_path / "mlflow.db").exists()


def test_missing_brain_and_unknown_policy(tmp_path, run_qnav):
    result = evaluate(run_qnav)
    assert result.returncode == 2 and "policy=brain needs brain=" in result.stderr
    result = evaluate(run_qnav, "policy=wander")
    assert result.returncode == 2 and "unknown policy 'wander'" in result.stderr

"""`qnav compare` builds its table from MLflow's search_runs, filtered by tags, sweep or run ids."""

import os
import subprocess
import sys

import mlflow
import numpy as np
import pandas as pd
import pytest
import scipy.stats

from qnav import tracking
from qnav.cli import main


def make_runs(uri):
    experiment = tracking.setup_experiment(uri, "qnav-dynamic")
    ids = {}
    for policy, targets in [("greedy", 30.0), ("random", 7.0), ("brain", 16.0)]:
        tags = {"qnav.policy": policy, "qnav.command": "evaluate", "qnav.sweep_id": "s1" if policy != "brain" else "s2"}
        with mlflow.start_run(experiment_id=experiment, run_name=f"eval-{policy}", tags=tags) as run:
            mlflow.log_metrics({"targets_per_1k": targets, "targets_per_1k_ci95": 1.0, "collision_index_mean": 0.05})
            ids[policy] = run.info.run_id
    return ids


@pytest.mark.heavy
def test_compare_filters_and_writes_table_and_chart(tmp_path, capsys):
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    ids = make_runs(uri)
    main(["compare", f"tracking.tracking_uri={uri}", "sweep=s1", f"hydra.run.dir={tmp_path / 'a'}"])
    frame = pd.read_csv(tmp_path / "a" / "comparison.csv")
    assert sorted(frame["qnav.policy"]) == ["greedy", "random"]
    assert set(frame["targets_per_1k"]) == {30.0, 7.0} and "targets_per_1k_ci95" in frame
    assert (tmp_path / "a" / "comparison.png").stat().st_size > 1000
    assert "eval-greedy" in (tmp_path / "a" / "comparison.md").read_text()

    main(["compare", f"tracking.tracking_uri={uri}", f"run_ids=[{ids['brain']}]", f"hydra.run.dir={tmp_path / 'b'}"])
    assert pd.read_csv(tmp_path / "b" / "comparison.csv")["run_id"].tolist() == [ids["brain"]]

    main(["compare", f"tracking.tracking_uri={uri}", "+tags={qnav.policy: random}", f"hydra.run.dir={tmp_path / 'c'}"])
    assert pd.read_csv(tmp_path / "c" / "comparison.csv")["qnav.policy"].tolist() == ["random"]
    capsys.readouterr()
    main(["compare", f"tracking.tracking_uri={uri}", "sweep=none", f"hydra.run.dir={tmp_path / 'd'}"])
    assert "no runs match" in capsys.readouterr().out

    with pytest.warns(FutureWarning, match="tracking_uri= is deprecated"):  # the old spelling still reads the store
        main(["compare", f"tracking_uri={uri}", "sweep=s1", f"hydra.run.dir={tmp_path / 'e'}"])
    assert len(pd.read_csv(tmp_path / "e" / "comparison.csv")) == 2


@pytest.mark.heavy
def test_compare_pools_runs_that_differ_only_in_their_training_seed(tmp_path):
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    experiment = tracking.setup_experiment(uri, "qnav-dynamic")
    rewards = {("0.9", "0"): 0.010, ("0.9", "1"): 0.014, ("0.99", "0"): 0.020, ("0.99", "1"): 0.021}
    for (gamma, seed), reward in rewards.items():
        with mlflow.start_run(experiment_id=experiment, run_name=f"g{gamma}-s{seed}"):
            mlflow.log_params({"algo.gamma": gamma, "seed": seed, "scenario.name": "dynamic"})
            mlflow.log_metrics({"reward_per_step": reward, "targets_per_1k": 10 * float(gamma)})
    main(["compare", f"tracking.tracking_uri={uri}", "metrics=[reward_per_step]", f"hydra.run.dir={tmp_path / 'p'}"])
    assert len(pd.read_csv(tmp_path / "p" / "comparison.csv")) == 4  # the runs, one by one
    pooled = pd.read_csv(tmp_path / "p" / "comparison_pooled.csv").set_index("recipe")
    assert sorted(pooled.index) == ["algo.gamma=0.9", "algo.gamma=0.99"]
    row = pooled.loc["algo.gamma=0.9"]
    assert row["runs"] == 2 and row["reward_per_step_n"] == 2 and str(row["seeds"]) == "0 1"
    assert row["reward_per_step"] == pytest.approx(0.012)
    half = scipy.stats.t.ppf(0.975, 1) * np.std([0.010, 0.014], ddof=1) / np.sqrt(2)
    assert row["reward_per_step_ci95"] == pytest.approx(half)
    assert "Pooled over training seeds" in (tmp_path / "p" / "comparison_pooled.md").read_text()


@pytest.mark.subprocess  # a fresh interpreter: the backend as a notebook would find it
def test_the_plots_leave_matplotlibs_backend_alone():
    probe = "import sys, matplotlib, qnav.eval.plots, qnav.eval.compare; "
    probe += "print(matplotlib.get_backend(), 'matplotlib.pyplot' in sys.modules)"
    env = {**os.environ, "MPLBACKEND": "svg"}
    out = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True)
    assert out.stdout.split() == ["svg", "False"], out.stderr[-1000:]  # a notebook keeps its inline backend

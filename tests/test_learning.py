"""Learning happens, not only code paths: a small study (conf/study/learning_check.yaml) in which the DQN, over 3
training seeds fixed beforehand, beats random and the greedy chaser by the paired test of docs/metrics.md."""

import subprocess
import sys

import pandas as pd
import pytest


@pytest.mark.subprocess  # qnav study, as CI runs it
def test_the_dqn_beats_random_and_the_greedy_chaser_by_the_paired_test(tmp_path):
    command = [
        sys.executable,
        "-m",
        "qnav.cli",
        "study",
        "study=learning_check",
        "num_envs=16",
        "steps=500",
        "seeds=[1000,1001,1002]",
        "compile_sim=false",  # 16 worlds: eager ticks cost less than a build
        "progress=false",
        f"tracking.tracking_uri=sqlite:///{tmp_path / 'mlflow.db'}",
        f"hydra.run.dir={tmp_path / 'study'}",
    ]
    result = subprocess.run(command, capture_output=True, text=True, timeout=1500)
    assert result.returncode == 0, result.stderr[-3000:]
    compared = pd.read_csv(tmp_path / "study" / "report" / "comparisons.csv").set_index(["b", "metric"])
    for baseline in ("random", "greedy"):
        row = compared.loc[(baseline, "reward_per_step")]
        assert row["verdict"] == f"dqn beats {baseline}", (row.to_dict(), result.stdout[-3000:])
        assert row["n"] == 3 and row["paired_over"] == "training seeds"

"""Learning happens, not only code paths: a short run on an easy scenario clearly beats the random policy."""

import re
import subprocess
import sys

import pytest

EASY = [
    "scenario.layout=open",
    "scenario.n_obstacles=4",
    "scenario.n_targets=16",
    "algo.total_frames=400000",
    "collector.workers=1",  # the default path: collection in its own process
    "eval.seeds=[0,1,2]",
    "eval.num_envs=32",
    "eval.steps=500",
    "progress=false",
]


@pytest.mark.slow  # compilation and 400k frames: three to five minutes
def test_a_short_run_on_an_easy_scenario_beats_random(tmp_path):
    command = [sys.executable, "-m", "qnav.cli", "train", *EASY, f"hydra.run.dir={tmp_path / 'run'}"]
    command.append(f"tracking.tracking_uri=sqlite:///{tmp_path / 'mlflow.db'}")
    result = subprocess.run(command, capture_output=True, text=True, timeout=1200)
    assert result.returncode == 0, result.stderr[-3000:]
    table = {  # the run's closing table: policy -> targets per 1k, contacts per 1k, reward per step
        policy: [float(cell.split(" ± ")[0]) for cell in cells.split(" | ")]
        for policy, cells in re.findall(r"^\| (dqn|random) \| (.*) \|$", result.stdout, re.M)
    }
    (targets, _, reward), random = table["dqn"], table["random"]
    assert reward > random[2] + 0.01, table  # measured: 0.0197 against 0.0034 (random meets few of 4 obstacles)
    assert targets > 2 * random[0], table  # measured: 22.0 against 5.4 per 1k

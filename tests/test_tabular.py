"""The paper's Algorithm 1: the table's discretisation, its update rule, training and evaluation."""

import math
import subprocess
import sys

import pytest
import torch

from qnav.agents.config import EpsilonConfig
from qnav.baselines.tabular import TabularQ, TabularSpec, discretise, train_tabular
from qnav.eval import evaluate
from qnav.sim import World, make_scenario


def test_discretisation_codes_nearest_target_and_obstacle():
    scenario = make_scenario("dynamic", n_targets=1, n_obstacles=1, layout="open", object_speed=0.0)
    world = World(scenario, 1, seed=0)
    world.robot_pos[:] = torch.tensor([350.0, 250.0])
    world.obj_pos[0, 0] = torch.tensor([400.0, 250.0])  # target at 0 deg, 40 px surface range: bin 1 of 3
    angle = math.radians(22 * 12)  # obstacle along ray 22 (264 deg, sector 22 * 8 // 30 = 5), 90 px surface range
    world.obj_pos[0, 1] = torch.tensor([350 + 100 * math.cos(angle), 250 + 100 * math.sin(angle)])
    spec = TabularSpec()
    state = int(discretise(world.sense(), 30, spec))
    target_code, obstacle_code = 0 * 3 + 1, (22 * 8 // 30) * 3 + int(90 / 120 * 3)
    assert state == ((target_code * spec.codes + obstacle_code) * 3 + 1) * 3 + 1
    assert 0 <= state < spec.states


def test_update_rule_and_averaging_of_shared_cells():
    agent = TabularQ(make_scenario("dynamic"))
    agent.table[7] = torch.tensor([0.0, 2.0, 0.0, 0.0])
    s, a = torch.tensor([3, 3]), torch.tensor([1, 1])
    agent.update(
        s, a, torch.tensor([1.0, 0.0]), torch.tensor([7, 7]), torch.tensor([False, True]), alpha=0.5, gamma=0.9
    )
    # targets 1 + 0.9 * 2 = 2.8 and 0 (terminal): the mean delta 1.4, times alpha
    assert agent.table[3, 1].item() == pytest.approx(0.5 * 1.4)


@pytest.mark.heavy
@pytest.mark.parametrize(
    "preset",
    [pytest.param("stationary", marks=pytest.mark.slow), pytest.param("dynamic", marks=pytest.mark.slow), "waterworld"],
)
def test_tabular_q_trains_saves_and_evaluates_on_each_preset(tmp_path, preset):
    scenario = make_scenario(preset)
    agent, history = train_tabular(
        scenario, EpsilonConfig(frames=5000), total_frames=40_000, num_envs=16, progress=False
    )
    assert history and agent.table.abs().sum() > 0
    loaded = TabularQ.load(agent.save(tmp_path), scenario)
    assert torch.equal(loaded.table, agent.table)
    window = {"burn_in": 20, "min_ticks": 400} if scenario.max_steps is None else {}  # a short steady state
    result = evaluate(scenario, loaded.act, num_envs=4, steps=50, seeds=(0, 1), **window)
    assert result.figures["targets_per_1k"] >= 0


@pytest.mark.slow  # two CLI processes (train, evaluate): about 40 s
def test_train_algo_tabular_q_then_evaluate_policy_tabular_q(tmp_path):
    uri = f"sqlite:///{tmp_path / 'db.sqlite'}"
    common = [sys.executable, "-m", "qnav.cli"]
    train = subprocess.run(
        [
            *common,
            "train",
            "algo=tabular_q",
            "algo.total_frames=8000",
            "collector.num_envs=16",
            "collector.compile_sim=false",
            "eval.steps=30",
            "eval.num_envs=2",
            "progress=false",
            f"tracking.tracking_uri={uri}",
            f"hydra.run.dir={tmp_path / 'run'}",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert train.returncode == 0, train.stderr[-2000:]
    assert "dynamic-tabular_q-linear-s0" in train.stdout
    ev = subprocess.run(
        [
            *common,
            "evaluate",
            "policy=tabular_q",
            f"brain={tmp_path / 'run' / 'tabular_q'}",
            "num_envs=2",
            "steps=30",
            "seeds=[0,1]",
            f"tracking.tracking_uri={uri}",
            f"hydra.run.dir={tmp_path / 'ev'}",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert ev.returncode == 0, ev.stderr[-2000:]
    assert "| targets_per_1k |" in ev.stdout

"""The collision index and the figures of metrics.md against hand-computed values and scripted runs."""

import math

import numpy as np
import pandas as pd
import pytest
import torch

from qnav.eval import evaluate
from qnav.eval.metrics import collision_index, episode_table, step_figures, with_intervals
from qnav.sim import World, make_scenario


def test_collision_index_hand_values():
    assert collision_index(0.0, 15) == 1.0
    assert collision_index(-3.0, 15) == 1.0  # overlap counts as contact
    assert collision_index(15.0, 15) == pytest.approx(math.exp(-2))  # exactly e^-2 at d_safe
    assert collision_index(7.5, 15) == pytest.approx(math.exp(-0.5))
    assert collision_index(float("inf"), 15) == 0.0
    d = np.linspace(0, 100, 50)
    assert np.all(np.diff(collision_index(d, 15)) < 0)  # monotone
    assert torch.allclose(collision_index(torch.tensor([0.0, 15.0]), 15), torch.tensor([1.0, math.exp(-2)]))


def scripted_steps():
    # two episodes of world 0: one ends by contact at step 3, one runs 2 steps unfinished
    return pd.DataFrame(
        {
            "clearance": [30.0, 10.0, -1.0, 20.0, 5.0],
            "caught": [1, 0, 0, 2, 0],
            "contacts": [0, 0, 1, 0, 0],
            "reward": [1.0, 0.0, -1.0, 2.0, 0.0],
            "done": [False, False, True, False, False],
            "episode": [0, 0, 0, 1, 1],
        }
    )


def test_step_figures_on_a_scripted_trajectory():
    f = step_figures(scripted_steps(), safety_distance=15)
    assert f["targets_per_1k"] == pytest.approx(1000 * 3 / 5)
    assert f["contacts_per_1k"] == pytest.approx(1000 * 1 / 5)
    assert f["reward_per_step"] == pytest.approx(2 / 5)
    assert f["safety_rate"] == pytest.approx(2 / 5)  # 30 and 20 are >= 15
    ci = [math.exp(-(c**2) / (2 * 7.5**2)) for c in (30, 10, 0, 20, 5)]
    assert f["ci_mean"] == pytest.approx(np.mean(ci)) and f["ci_max"] == 1.0
    assert f["ci_violation_rate"] == pytest.approx(3 / 5)  # 10, contact and 5 have CI > 0.14
    assert f["min_clearance"] == -1.0
    assert f["episode_return"] == 0.0 and f["episode_length"] == 3 and f["episodes_without_contact"] == 0.0
    episodes = episode_table(scripted_steps())
    assert episodes["finished"].tolist() == [True, False] and episodes["targets"].tolist() == [1, 2]


def test_intervals_over_seeds():
    out = with_intervals([{"a": 1.0}, {"a": 3.0}])
    assert out["a"] == 2.0 and out["a_ci95"] == pytest.approx(1.96 * math.sqrt(2) / math.sqrt(2))


def test_evaluation_counts_the_simulators_events():
    scenario = make_scenario("stationary", n_targets=10, n_obstacles=10)
    seen = {"caught": 0, "contacts": 0}

    def policy(obs):
        return torch.ones(obs.shape[0], dtype=torch.long)

    result = evaluate(scenario, policy, num_envs=4, steps=200, seeds=(0, 1))
    assert len(result.steps) == 2 * 4 * 200
    from qnav.eval.rollout import EVAL_SEED_OFFSET

    for seed in (0, 1):  # the same worlds, stepped by hand, give the same counts
        world = World(scenario, 4, seed=EVAL_SEED_OFFSET + seed)
        for _ in range(200):
            out = world.step(torch.ones(4, dtype=torch.long))
            seen["caught"] += int(out.caught.sum())
            seen["contacts"] += int(out.contacts.sum())
            world.reset(out.terminated | out.truncated)
    assert result.steps["caught"].sum() == seen["caught"] and result.steps["contacts"].sum() == seen["contacts"]

"""Each baseline runs on each preset, reading only the laser; the greedy one heads for what it sees."""

import pytest
import torch

from qnav.baselines import BASELINES, make_baseline
from qnav.eval import evaluate
from qnav.sim import World, make_scenario


@pytest.mark.heavy
@pytest.mark.parametrize("name", BASELINES)
@pytest.mark.parametrize("preset", ["stationary", "dynamic", "waterworld"])
def test_baseline_runs_on_preset(name, preset):
    scenario = make_scenario(preset)
    window = {"burn_in": 20, "min_ticks": 400} if scenario.max_steps is None else {}  # a short steady state
    result = evaluate(scenario, make_baseline(name, scenario), num_envs=4, steps=60, seeds=(0, 1), **window)
    assert result.figures["targets_per_1k"] >= 0 and 0 <= result.figures["collision_index_mean"] <= 1
    assert result.figures["robot_ticks"] == 2 * 4 * 60 and result.figures["burn_in"] == window.get("burn_in", 0)


def test_greedy_turns_towards_a_seen_target():
    scenario = make_scenario("dynamic", n_targets=1, n_obstacles=0, layout="open", object_speed=0.0)
    world = World(scenario, 2, seed=0)
    world.robot_pos[:] = torch.tensor([350.0, 250.0])
    world.obj_pos[0, 0] = torch.tensor([300.0, 250.0])  # to the left
    world.obj_pos[1, 0] = torch.tensor([350.0, 300.0])  # below (y down)
    act = make_baseline("greedy", scenario)
    assert act(world.sense()).tolist() == [0, 3]  # vx -= a, vy += a


def test_potential_field_backs_off_an_obstacle():
    scenario = make_scenario("dynamic", n_targets=0, n_obstacles=1, layout="open", object_speed=0.0)
    world = World(scenario, 1, seed=0)
    world.robot_pos[:] = torch.tensor([350.0, 250.0])
    world.obj_pos[0, 0] = torch.tensor([375.0, 250.0])  # just to the right
    assert make_baseline("potential_field", scenario)(world.sense()).tolist() == [0]  # move left


def test_unknown_baseline():
    with pytest.raises(ValueError, match="unknown baseline 'wander'"):
        make_baseline("wander", make_scenario("dynamic"))

"""The chase task's privileged ceiling (`qnav.planning.chase_oracle`): it plans on the simulator's true state."""

import pytest
import torch

from qnav.baselines import make_baseline
from qnav.eval import evaluate
from qnav.planning.chase_oracle import ChaseOracle, ChaseOracleConfig
from qnav.sim import World, make_scenario

SMALL = ChaseOracleConfig(samples=16, horizon=12)


def test_it_heads_for_a_target_and_away_from_an_obstacle():
    scenario = make_scenario("dynamic", layout="open", n_targets=1, n_obstacles=1, object_speed=0.0)
    world = World(scenario, 2, seed=0)
    centre = torch.tensor([350.0, 250.0])
    world.robot_pos[:] = centre
    world.robot_vel.zero_()
    world.obj_target[:] = torch.tensor([True, False])
    world.obj_pos[0] = torch.stack([centre + torch.tensor([60.0, 0.0]), centre + torch.tensor([-60.0, 0.0])])
    world.obj_pos[1] = torch.stack([centre + torch.tensor([0.0, -60.0]), centre + torch.tensor([0.0, 60.0])])
    actions = ChaseOracle(world, SMALL)(world.obs)
    assert actions.tolist() == [1, 2]  # +x towards world 0's target, -y towards world 1's


@pytest.mark.slow  # eager imagined ticks: a minute or two
def test_it_out_earns_the_laser_baselines_on_the_same_worlds():
    scenario = make_scenario("dynamic", layout="open")
    planner = lambda world: ChaseOracle(world, SMALL)
    oracle = evaluate(scenario, None, 4, 150, (0,), planner=planner).figures
    for name in ("greedy", "potential_field"):
        baseline = evaluate(scenario, make_baseline(name, scenario), 4, 150, (0,)).figures
        assert oracle["reward_per_step"] > baseline["reward_per_step"], (name, oracle, baseline)

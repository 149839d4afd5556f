"""The planners that choose the action themselves: A* + DWA (laser only) and the privileged oracle."""

import pytest
import torch

from qnav.eval import evaluate
from qnav.planning import Navigator, OracleConfig
from qnav.planning.dwa import DWAConfig
from qnav.sim import World, make_scenario

OPEN = make_scenario("office_goal_static", layout="open", n_obstacles=0)


def dwa_in_open_space(robot, goal):
    """A DWA navigator over one world of an empty open box, its robot and goal placed by hand."""
    world = World(OPEN, 1, seed=0)
    world.robot_pos[0], world.goal[0], world.robot_vel[0] = torch.tensor(robot), torch.tensor(goal), 0.0
    navigator = Navigator("dwa")
    world.attach(navigator(world))
    return world, navigator


def reading(world, obstacle_ray=None, obstacle_range=0.0, own_vx=0.0):
    """A laser reading with nothing in sight but one obstacle on `obstacle_ray` at `obstacle_range` (world
    units, to its surface), the robot moving right at `own_vx`."""
    n_rays = OPEN.sensor.n_rays
    rays = torch.ones(1, n_rays, 5)
    rays[..., 3:] = 0.0
    if obstacle_ray is not None:
        rays[0, obstacle_ray, 2] = obstacle_range / OPEN.sensor.max_range
    own = torch.tensor([[own_vx / OPEN.terminal_speed, 0.0]])
    return torch.cat([rays.reshape(1, -1), own], 1)


def test_dwa_turns_away_from_an_obstacle_its_model_says_it_would_hit():
    world, navigator = dwa_in_open_space([200.0, 250.0], [500.0, 250.0])  # the goal straight to the right
    planner = navigator.planner
    assert int(navigator.act(reading(world, own_vx=5.0))) == 1, "nothing in the way: push right, toward the goal"
    ahead = reading(world, obstacle_ray=0, obstacle_range=30.0, own_vx=5.0)  # ray 0 points right (+x)
    first, _, obstacle_gap, wall_gap = planner.predict(ahead)
    admissible = planner.admissible(ahead, obstacle_gap, wall_gap).all(-1)[0]
    assert not admissible[first[0] == 1].any(), "every candidate that pushes right first hits the obstacle"
    assert admissible.any()
    action = int(navigator.act(ahead))
    assert action != 1 and action in first[0, admissible].tolist()


@pytest.mark.heavy
def test_dwa_acts_only_admissible_candidates_in_a_crowded_rollout():
    scenario = make_scenario("office_goal_dynamic")
    world = World(scenario, 8, seed=3)
    navigator = Navigator("dwa")
    world.attach(navigator(world))
    planner, checked = navigator.planner, 0
    for _ in range(60):
        first, _, obstacle_gap, wall_gap = planner.predict(world.obs)
        admissible = planner.admissible(world.obs, obstacle_gap, wall_gap).all(-1)
        action = navigator.act(world.obs)
        for i in admissible.any(-1).nonzero().flatten().tolist():
            assert int(action[i]) in first[i, admissible[i]].tolist()
            checked += 1
        out = world.step(action)
        world.reset(out.terminated | out.truncated)
    assert checked > 400


def test_shield_vetoes_the_push_into_an_obstacle_and_keeps_a_safe_one():
    world = World(OPEN, 1, seed=0)
    world.robot_pos[0], world.goal[0], world.robot_vel[0] = (
        torch.tensor([200.0, 250.0]),
        torch.tensor([500.0, 250.0]),
        0.0,
    )
    always_right = torch.ones(1, dtype=torch.long)
    shield = DWAConfig(shield_margin=2.0)  # the test's geometry, whatever the tuned default
    navigator = Navigator("shield", policy=lambda obs: always_right.expand(obs.shape[0]), dwa=shield)
    world.attach(navigator(world))
    planner = navigator.planner
    clear = reading(world, own_vx=5.0)
    assert planner.safe_actions(clear).all()
    assert int(navigator.act(clear)) == 1, "nothing in sight: the policy's push stands"
    ahead = reading(world, obstacle_ray=0, obstacle_range=25.0, own_vx=5.0)  # 15 units from its surface, closing at 5
    safe = planner.safe_actions(ahead)[0]
    assert not safe[1] and safe[0], "after pushing on nothing avoids it; after braking (left) the dynamic window can"
    assert int(navigator.act(ahead)) == int(planner.act(ahead)) != 1, "vetoed: the dynamic window's choice"


@pytest.mark.heavy
def test_shielded_policy_acts_only_safe_actions_where_there_are_any():
    world = World(make_scenario("office_goal_dynamic"), 8, seed=3)
    generator = torch.Generator().manual_seed(0)
    navigator = Navigator("shield", policy=lambda obs: torch.randint(0, 4, (obs.shape[0],), generator=generator))
    world.attach(navigator(world))
    planner, vetoed = navigator.planner, 0
    for _ in range(60):
        safe = planner.safe_actions(world.obs)
        state = generator.get_state()
        proposed = torch.randint(0, 4, (8,), generator=generator)
        generator.set_state(state)
        action = navigator.act(world.obs)
        kept = safe.gather(1, proposed[:, None])[:, 0]
        assert torch.equal(action[kept], proposed[kept])
        assert torch.equal(action[~kept], planner.act(world.obs)[~kept])
        vetoed += int((~kept).sum())
        out = world.step(action)
        world.reset(out.terminated | out.truncated)
    assert vetoed > 0, "the random policy proposes an unsafe push somewhere: the veto is exercised"
    assert navigator.override_rate == pytest.approx(vetoed / (60 * 8))


def test_oracle_predicts_the_simulator_exactly():
    world = World(make_scenario("office_goal_dynamic"), 8, seed=5)
    navigator = Navigator("oracle", oracle=OracleConfig(horizon=40))
    world.attach(navigator(world))
    plans = torch.randint(0, 4, (8, 1, 40), generator=torch.Generator().manual_seed(0))
    positions, gap, _ = navigator.planner.simulate(plans)
    touched = torch.zeros(8, 40, dtype=torch.bool)
    for t in range(40):
        out = world.step(plans[:, 0, t])
        assert torch.equal(world.robot_pos, positions[:, 0, t])
        touched[:, t] = out.contacts > 0
    assert torch.equal(touched, gap[:, 0] < 0)
    assert touched.any(), "the random plans touch an obstacle somewhere: the contact rule is exercised"


@pytest.mark.slow
def test_oracle_reaches_every_goal_in_an_empty_office():
    empty = make_scenario("office_goal_static", n_obstacles=0)
    navigator = Navigator("oracle")
    figures = evaluate(empty, navigator.act, 16, 100, (0,), guide=navigator).figures
    assert figures["success_rate"] == 1.0

"""Obstacles that walk like people (`obstacle_motion: social_force`, qnav.sim.physics.steer_obstacles)."""

import math

import pytest
import torch

from qnav.sim import ConfigError, World, make_scenario, native_tick
from qnav.sim.geometry import segment_distance

RADIUS = 10.0  # the objects' and the robot's


def run(motion: str, objects, robot_at=(650.0, 450.0), ticks=150, **social_force):
    """Obstacles (x, y, vx, vy) in an open world with the robot held still at `robot_at`: the closest two of them
    came (centre to centre), the robot's least clearance, the least gap between an obstacle's centre and a wall,
    and the obstacles' speeds at the end."""
    scenario = make_scenario(
        "dynamic",
        layout="open",
        n_targets=0,
        n_obstacles=len(objects),
        obstacle_motion=motion,
        social_force=social_force,
        obstacle_contact="respawn",
        max_steps=None,
    )
    world = World(scenario, 1, seed=0)
    for i, (x, y, vx, vy) in enumerate(objects):
        world.obj_pos[0, i], world.obj_vel[0, i] = torch.tensor([x, y]), torch.tensor([vx, vy])
    closest, clearance, wall = math.inf, math.inf, math.inf
    for tick in range(ticks):
        world.robot_pos[0], world.robot_vel[0] = torch.tensor(robot_at), 0.0
        out = world.step(torch.tensor([tick % 2]))
        if len(objects) > 1:
            closest = min(closest, torch.pdist(world.obj_pos[0]).min().item())
        clearance = min(clearance, out.clearance[0].item())
        wall = min(wall, segment_distance(world.obj_pos[0], world.seg_a, world.seg_e).min().item())
    return closest, clearance, wall, world.obj_vel[0].norm(dim=-1)


HEAD_ON = ((200.0, 250.0, 2.5, 0.0), (400.0, 253.0, -2.5, 0.0))  # nearly on one line, toward each other
TOWARD_ROBOT = ((200.0, 252.0, 2.5, 0.0),)  # the robot stands at (350, 250)
TOWARD_WALL = ((350.0, 100.0, 0.3, -2.5),)  # up, at the top wall


def test_two_walkers_on_a_collision_course_keep_apart_and_walk_on():
    straight, *_ = run("straight", HEAD_ON)
    assert straight < 2 * RADIUS  # straight obstacles pass through each other (no object collisions)
    walked, _, _, speeds = run("social_force", HEAD_ON)
    assert walked >= 2 * RADIUS
    assert torch.allclose(speeds, torch.tensor(2.5), atol=0.05)  # back at object_speed once past each other


def test_a_walker_steps_around_the_robot_unless_the_robot_is_invisible_to_it():
    assert run("straight", TOWARD_ROBOT, robot_at=(350.0, 250.0))[1] < 0  # it runs into the robot
    assert run("social_force", TOWARD_ROBOT, robot_at=(350.0, 250.0))[1] > 0
    assert run("social_force", TOWARD_ROBOT, robot_at=(350.0, 250.0), avoid_robot=False)[1] < 0


def test_a_walker_turns_before_the_wall_a_straight_obstacle_bounces_off():
    assert run("straight", TOWARD_WALL)[2] == pytest.approx(RADIUS, abs=1e-3)  # touched, reflected
    assert run("social_force", TOWARD_WALL)[2] > RADIUS + 0.5
    assert run("social_force", TOWARD_WALL, wall_strength=0.0)[2] == pytest.approx(RADIUS, abs=1e-3)


def overlaps(motion: str, worlds: int = 8, ticks: int = 60) -> int:
    """Pairs of live obstacles overlapping, summed over the ticks of `dynamic` with `motion`, random actions;
    each tick checks that the obstacles keep within the speed bound and the targets move straight."""
    world = World(make_scenario("dynamic", obstacle_motion=motion), worlds, seed=1)
    generator = torch.Generator().manual_seed(1)
    count = 0
    for _ in range(ticks):
        speed, age, alive = world.obj_vel.norm(dim=-1), world.obj_age.clone(), world.obj_alive.clone()
        out = world.step(torch.randint(0, 4, (worlds,), generator=generator))
        obstacles = world.obj_alive & ~world.obj_target
        assert (world.obj_vel.norm(dim=-1)[obstacles] <= math.sqrt(2) * 2.5 + 1e-4).all()
        kept = world.obj_target & alive & world.obj_alive & (world.obj_age == age + 1)  # neither caught nor new
        assert torch.allclose(world.obj_vel.norm(dim=-1)[kept], speed[kept], atol=1e-4)  # bounces keep speed
        gaps = torch.cdist(world.obj_pos, world.obj_pos) + torch.eye(world.num_objects) * 1e3
        count += int((gaps < 2 * RADIUS)[obstacles[:, :, None] & obstacles[:, None, :]].sum()) // 2
        world.reset(out.terminated | out.truncated)
    return count


def test_a_crowd_in_the_office_overlaps_far_less_stays_within_the_speed_bound_and_targets_move_straight():
    straight, crowd = overlaps("straight"), overlaps("social_force")
    assert straight > 100  # about one overlapping pair per world and tick
    assert crowd < straight / 10


def test_the_settings_are_checked_and_the_c_kernels_leave_the_crowd_to_the_torch_tick():
    with pytest.raises(ConfigError, match="obstacle_motion: social_force needs moving objects"):
        make_scenario("stationary", obstacle_motion="social_force")
    with pytest.raises(ConfigError, match=r"social_force\.relax: must be > 0"):
        make_scenario("dynamic", obstacle_motion="social_force", social_force={"relax": 0})
    with pytest.raises(ConfigError, match=r"social_force\.anisotropy: must be in \[0, 1\]"):
        make_scenario("dynamic", social_force={"anisotropy": 2})
    crowd = World(make_scenario("dynamic", obstacle_motion="social_force"), 2, seed=0, native_kernels=True)
    assert not isinstance(crowd.graphs.advance, native_tick.Advance)
    crowd.step(torch.tensor([0, 1]))
    if native_tick.load() is not None:  # where a C compiler builds them, the paper's motion keeps the kernels
        plain = World(make_scenario("dynamic"), 2, seed=0, native_kernels=True)
        assert isinstance(plain.graphs.advance, native_tick.Advance)

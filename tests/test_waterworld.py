"""The waterworld preset: the REINFORCEjs demo's constants and tick order, as world.md gives them."""

import math

import pytest
import torch

from qnav.sim import World, make_scenario


def test_constants_of_the_demo():
    c = make_scenario("waterworld")
    assert (c.width, c.height, c.layout.value, c.boundary.value) == (700, 500, "open", "clamp")
    assert (c.n_objects, c.random_types, c.object_radius, c.object_speed) == (50, True, 10, 2.5)
    assert (c.respawn.value, c.max_steps, c.robot_start) == ("waterworld", None, [300.0, 300.0])
    assert (c.refill_every, c.refill_prob, c.max_age, c.age_check_every, c.age_removal_prob) == (
        10,
        0.25,
        5000,
        100,
        0.1,
    )
    assert (c.reward.target, c.reward.obstacle, c.reward.safety_penalty) == (1, -1, 0)
    world = World(c, 2, seed=0)
    assert world.robot_pos.tolist() == [[300.0, 300.0]] * 2
    lo, hi = world.obj_pos.amin().item(), world.obj_pos.amax().item()
    assert lo >= 20 and hi <= 680 and world.obj_pos[..., 1].amax() <= 480
    assert world.obj_vel.abs().amax() <= 2.5
    # eyes: k * 0.21 rad along (sin, cos)
    angles = torch.arange(30) * 0.21
    assert torch.allclose(world.ray_dirs, torch.stack((angles.sin(), angles.cos()), -1), atol=1e-6)


def one_item_world():
    world = World(make_scenario("waterworld", n_objects=1), 1, seed=0)
    world.obj_alive[:] = True
    world.obj_target[:] = True
    return world


def test_robot_clamped_to_1_and_stopped():
    world = one_item_world()
    world.obj_pos[:] = torch.tensor([600.0, 100.0])
    world.robot_pos[:] = torch.tensor([1.5, 300.0])
    world.robot_vel[:] = torch.tensor([-3.0, 2.0])
    out = world.step(torch.tensor([0]))
    assert world.robot_pos[0].tolist() == pytest.approx([1.0, 300.0 + 1.9])  # v = (v + a) * 0.95, then clamp x
    assert world.robot_vel.tolist() == [[0.0, 0.0]] and out.wall_contact.item()
    assert out.reward.item() == 0.0  # no wall penalty


def test_catch_is_checked_before_the_item_moves():
    world = one_item_world()
    world.robot_pos[:] = torch.tensor([300.0, 300.0])
    world.robot_vel[:] = 0.0
    # after the robot moves right by 0.95 the item is 19.5 away: caught, although it moves away this tick
    world.obj_pos[:] = torch.tensor([300.0 + 0.95 + 19.5, 300.0])
    world.obj_vel[:] = torch.tensor([2.5, 0.0])
    out = world.step(torch.tensor([1]))
    assert out.caught.item() == 1 and out.reward.item() == 1.0


def test_item_bounces_by_sign_flip_at_the_border():
    world = one_item_world()
    world.obj_pos[:] = torch.tensor([698.5, 250.0])
    world.obj_vel[:] = torch.tensor([2.0, 1.0])
    world.step(torch.tensor([0]))
    assert world.obj_pos.tolist() == [[[699.0, 251.0]]]  # clamped to W - 1
    assert world.obj_vel.tolist() == [[[-2.0, 1.0]]]


@pytest.mark.heavy
def test_refill_on_every_10th_tick_with_probability_a_quarter():
    world = World(make_scenario("waterworld"), 4000, seed=1)
    world.obj_alive[:, :] = False  # an empty world refills one item per 10th tick w.p. 0.25
    counts = [0.0]
    for tick in range(1, 21):
        world.step(torch.zeros(4000, dtype=torch.long))
        counts.append(world.obj_alive.sum(-1).float().mean().item())
        if tick % 10:  # no item appears between refill ticks (catches may remove some)
            assert counts[-1] <= counts[-2]
    counts = counts[1:]
    assert counts[8] == 0
    assert counts[9] == pytest.approx(0.25, abs=0.03) and counts[19] == pytest.approx(0.5, abs=0.04)
    assert world.obj_alive.sum(-1).max() <= 2


def test_old_items_removed_on_every_100th_tick_with_probability_a_tenth():
    world = World(make_scenario("waterworld"), 200, seed=2)
    world.robot_pos[:] = torch.tensor([1.0, 1.0])
    world.obj_pos[..., 0] = world.obj_pos[..., 0].clamp_min(200)  # keep items away from the robot
    world.obj_age[:] = 6000
    for _ in range(99):
        world.step(torch.zeros(200, dtype=torch.long))
    alive = world.obj_alive.sum().item()
    world.step(torch.zeros(200, dtype=torch.long))  # tick 100
    removed = alive - world.obj_alive.sum().item()
    assert removed / alive == pytest.approx(0.1, abs=0.02)
    assert math.isclose(world.obj_age.max().item(), 6100)


def test_terminated_and_truncated_are_separate_tensors():
    out = one_item_world().step(torch.tensor([0]))  # continuing, contacts respawn: both all false
    assert out.terminated.data_ptr() != out.truncated.data_ptr()
    out.terminated[:] = True  # a consumer writing one flag leaves the other alone
    assert not out.truncated.any()

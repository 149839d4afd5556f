"""Physics invariants of the batched world, with hypothesis choosing scenarios, seeds and actions."""

import math

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from qnav.sim import World, make_scenario
from qnav.sim.geometry import Walls, segment_distance, segment_push, segment_push_walls

SETTINGS = settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])

scenarios = st.fixed_dictionaries(
    {
        "layout": st.sampled_from(["open", "office"]),
        "object_speed": st.sampled_from([0.0, 1.0, 2.5, 6.0]),
        "n_targets": st.integers(0, 20),
        "n_obstacles": st.integers(0, 20),
        "obstacle_contact": st.sampled_from(["respawn", "terminate"]),
        "wall_contact": st.sampled_from(["stop", "slide"]),
        "object_collisions": st.booleans(),
    }
)


def run(overrides, seed, steps=40, batch=6):
    world = World(make_scenario("dynamic", **overrides), batch, seed=seed)
    gen = torch.Generator().manual_seed(seed)
    history = []
    for _ in range(steps):
        before = {
            k: v.clone()
            for k, v in zip(
                ("pos", "vel", "age", "alive"),
                (world.obj_pos, world.obj_vel, world.obj_age, world.obj_alive),
                strict=True,
            )
        }
        out = world.step(torch.randint(0, 4, (batch,), generator=gen))
        history.append((before, out))
        done = out.terminated | out.truncated
        if done.any():
            world.reset(done)
    return world, history


@pytest.mark.heavy
@SETTINGS
@given(overrides=scenarios, seed=st.integers(0, 10_000))
def test_robot_and_objects_stay_in_the_world_and_out_of_walls(overrides, seed):
    world = World(make_scenario("dynamic", **overrides), 6, seed=seed)
    gen = torch.Generator().manual_seed(seed)
    c = world.config
    for _ in range(40):
        out = world.step(torch.randint(0, 4, (6,), generator=gen))
        robot_gap = segment_distance(world.robot_pos, world.seg_a, world.seg_e)
        assert torch.all(robot_gap >= c.robot_radius - 1e-3)
        assert torch.all((world.robot_pos > 0) & (world.robot_pos < torch.tensor([c.width, c.height])))
        if world.num_objects and not c.object_collisions:  # collisions may push objects into walls for a tick
            gap = segment_distance(world.obj_pos, world.seg_a, world.seg_e)
            assert torch.all(gap[world.obj_alive] >= c.object_radius - 1e-3)
        assert torch.all((world.obj_pos >= 0) & (world.obj_pos <= torch.tensor([c.width, c.height])))
        world.reset(out.terminated | out.truncated)


@pytest.mark.heavy
@SETTINGS
@given(seed=st.integers(0, 10_000), layout=st.sampled_from(["open", "office"]))
def test_stationary_objects_never_move(seed, layout):
    world, history = run({"object_speed": 0.0, "layout": layout}, seed)
    for before, _ in history:
        assert torch.all(before["vel"] == 0)
    moved = 0
    for (before, _), (after, _) in zip(history, history[1:], strict=False):
        kept = before["alive"] & after["alive"] & (after["age"] == before["age"] + 1)
        assert torch.equal(after["pos"][kept], before["pos"][kept])
        moved += int(kept.sum())
    assert moved > 0


@pytest.mark.heavy
@SETTINGS
@given(seed=st.integers(0, 10_000), speed=st.sampled_from([1.0, 2.5, 6.0]), layout=st.sampled_from(["open", "office"]))
def test_bouncing_preserves_speed(seed, speed, layout):
    world, history = run({"object_speed": speed, "layout": layout}, seed, steps=60)
    bounces = 0
    for (before, _), (after, _) in zip(history, history[1:], strict=False):
        kept = before["alive"] & after["alive"] & (after["age"] == before["age"] + 1)
        s0 = torch.linalg.vector_norm(before["vel"], dim=-1)[kept]
        s1 = torch.linalg.vector_norm(after["vel"], dim=-1)[kept]
        assert torch.allclose(s0, s1, rtol=1e-5, atol=1e-5)
        bounces += int((before["vel"][kept] != after["vel"][kept]).any(-1).sum())
    assert bounces > 0  # some object did bounce in 60 ticks


@pytest.mark.parametrize("name", ["stationary", "dynamic", "waterworld"])
def test_seeded_runs_repeat_exactly(name):
    def trajectory(seed):
        world = World(make_scenario(name), 4, seed=seed)
        gen = torch.Generator().manual_seed(7)
        states = []
        for _ in range(50):
            out = world.step(torch.randint(0, 4, (4,), generator=gen))
            world.reset(out.terminated | out.truncated)
            states.append(torch.cat([world.robot_pos.flatten(), world.obj_pos.flatten(), out.reward]))
        return torch.stack(states)

    assert torch.equal(trajectory(3), trajectory(3))
    assert not torch.equal(trajectory(3), trajectory(4))


def test_actions_follow_world_md():
    scenario = make_scenario("dynamic", layout="open", n_targets=0, n_obstacles=0, robot_start=[350.0, 250.0])
    world = World(scenario, 4, seed=0)
    world.step(torch.tensor([0, 1, 2, 3]))
    d = 0.95  # v = (0 + a) * damping, p += v
    assert torch.allclose(world.robot_vel, torch.tensor([[-d, 0], [d, 0], [0, -d], [0, d]]))
    expected = torch.tensor([[350 - d, 250], [350 + d, 250], [350, 250 - d], [350, 250 + d]])
    assert torch.allclose(world.robot_pos, expected)


def test_robot_cannot_tunnel_through_a_wall_at_full_speed():
    scenario = make_scenario("dynamic", layout="office", n_targets=0, n_obstacles=0, robot_start=[250.0, 250.0])
    world = World(scenario, 1, seed=0)
    for _ in range(200):  # push right, into the room's right wall at x = 300, at the terminal speed of 19
        world.step(torch.tensor([1]))
        assert world.robot_pos[0, 0] <= 300 - 10 + 1e-3
    assert world.robot_vel[0, 0] == 0  # wall_contact: stop


def test_catching_rewards_and_respawns_a_target():
    scenario = make_scenario("stationary", n_targets=1, n_obstacles=0, reward={"safety_penalty": 0.0})
    world = World(scenario, 1, seed=0)
    world.obj_pos[0, 0] = world.robot_pos[0] + torch.tensor([15.0, 0.0])
    out = world.step(torch.tensor([1]))
    assert out.caught.tolist() == [1] and out.reward.tolist() == [1.0]
    assert world.obj_alive.all() and world.obj_age[0, 0] == 0
    assert torch.linalg.vector_norm(world.obj_pos[0, 0] - world.robot_pos[0]) >= 20


def test_contact_terminates_with_minus_one_and_safety_penalty():
    scenario = make_scenario("stationary", n_targets=0, n_obstacles=1, reward={"safety_penalty": 0.5})
    world = World(scenario, 2, seed=0)
    world.robot_pos[:] = torch.tensor([350.0, 50.0])
    world.robot_vel[:] = 0.0
    world.obj_pos[0, 0] = torch.tensor([350.0 + 25.0, 50.0])  # surface gap 5 - 0.95 after moving right
    world.obj_pos[1, 0] = torch.tensor([350.0 + 35.0, 50.0])  # gap 15 - 0.95 = 14.05 < d_safe
    out = world.step(torch.tensor([1, 1]))
    assert out.terminated.tolist() == [False, False]
    gap = torch.tensor([5 - 0.95, 15 - 0.95])
    assert out.clearance.tolist() == pytest.approx(gap.tolist(), abs=1e-4)
    assert out.reward.tolist() == pytest.approx((-0.5 * (1 - gap / 15)).tolist(), abs=1e-5)
    world.obj_pos[0, 0] = world.robot_pos[0] + torch.tensor([15.0, 0.0])
    out = world.step(torch.tensor([1, 1]))
    assert out.terminated[0] and out.contacts[0] == 1
    assert out.reward[0].item() == pytest.approx(-1 - 0.5)  # clearance < 0 counts as 0 in the penalty


def test_a_flat_safety_step_cost_inside_the_safety_distance_only():
    scenario = make_scenario(
        "stationary", n_targets=0, n_obstacles=1, reward={"safety_penalty": 0.0, "safety_step": 0.05}
    )
    world = World(scenario, 2, seed=0)
    world.robot_pos[:] = torch.tensor([350.0, 50.0])
    world.robot_vel[:] = 0.0
    world.obj_pos[0, 0] = torch.tensor([350.0 + 35.0, 50.0])  # gap 14.05 after moving right: inside d_safe
    world.obj_pos[1, 0] = torch.tensor([350.0 + 37.0, 50.0])  # gap 16.05: outside
    out = world.step(torch.tensor([1, 1]))
    assert out.reward.tolist() == pytest.approx([-0.05, 0.0])


def test_an_idle_cost_while_slow_pressed_against_a_wall_or_not():
    scenario = make_scenario(
        "dynamic", layout="office", n_targets=0, n_obstacles=0, reward={"safety_penalty": 0.0, "idle": -0.1}
    )
    world = World(scenario, 3, seed=0)
    world.robot_pos[:] = torch.tensor([[290.0, 250.0], [250.0, 250.0], [250.0, 250.0]])  # world 0 at x = 300's wall
    world.robot_vel[:] = torch.tensor([[0.0, 0.0], [0.0, 0.0], [5.0, 0.0]])
    out = world.step(torch.tensor([1, 1, 1]))  # 0: pushed into the wall, stopped; 1: 0.95 per tick; 2: 5.7
    assert world.robot_vel[0, 0] == 0 and world.robot_vel[1, 0] == pytest.approx(0.95)
    assert out.reward.tolist() == pytest.approx([-0.1, -0.1, 0.0])


def test_truncation_at_max_steps():
    world = World(make_scenario("stationary", n_obstacles=0, max_steps=5), 3, seed=0)
    for i in range(5):
        out = world.step(torch.zeros(3, dtype=torch.long))
        assert out.truncated.tolist() == [i == 4] * 3
    world.reset(out.truncated)
    assert world.steps.tolist() == [0, 0, 0]


def test_partial_reset_leaves_other_worlds_alone():
    world = World(make_scenario("dynamic"), 3, seed=0)
    for _ in range(3):
        world.step(torch.ones(3, dtype=torch.long))
    keep = world.robot_pos[1:].clone(), world.obj_pos[1:].clone()
    obs_before = world.obs
    world.reset(torch.tensor([True, False, False]))
    assert torch.equal(world.robot_pos[1:], keep[0]) and torch.equal(world.obj_pos[1:], keep[1])
    assert world.steps.tolist() == [0, 3, 3]
    assert not torch.equal(world.obs[0], obs_before[0]) and torch.equal(world.obs[1:], obs_before[1:])


def test_spawn_is_free_of_walls_and_robot():
    world = World(make_scenario("stationary"), 64, seed=0)
    gap = segment_distance(world.obj_pos, world.seg_a, world.seg_e)
    assert torch.all(gap >= world.config.object_radius + world.config.spawn_margin - 1e-4)
    robot_gap = torch.linalg.vector_norm(world.obj_pos - world.robot_pos[:, None], dim=-1)
    assert torch.all(robot_gap >= 20 + world.config.spawn_margin - 1e-4)
    assert math.isclose(world.obj_target.float().mean().item(), 0.5)


@pytest.mark.parametrize("traced", [False, True])
def test_unrolled_wall_push_matches_the_general_push(traced, monkeypatch):
    """`segment_push_walls` gives `segment_push`'s values bitwise, for the office walls and for slanted custom
    segments, near walls and across them: in the form graphs trace (one segment at a time, axis-aligned segments
    special-cased; here by posing as a trace) and the eager one (all segments at once)."""
    monkeypatch.setattr(torch.compiler, "is_compiling", lambda: traced)
    segments = torch.tensor(
        [
            *([0, 0, 700, 0], [700, 0, 700, 500], [100, 100, 300, 100], [300, 100, 300, 400], [300, 400, 100, 400]),
            *([100, 100, 300, 250], [400, 400, 650, 120], [350, 50, 350.5, 200]),
        ],
        dtype=torch.float32,
    )
    seg_a, seg_e = segments[:, :2].contiguous(), (segments[:, 2:] - segments[:, :2]).contiguous()
    walls = Walls(seg_a, seg_e)
    assert walls.kinds == ["h", "v", "h", "v", "h", "g", "g", "g"]
    gen = torch.Generator().manual_seed(0)
    pos = torch.rand(20000, 2, generator=gen) * torch.tensor([700.0, 500.0])
    prev = pos + (torch.rand(20000, 2, generator=gen) - 0.5) * 30  # some cross a wall's line
    expected = segment_push(pos, prev, 10.0, seg_a, seg_e)
    got = torch.stack(segment_push_walls(*pos.unbind(-1), *prev.unbind(-1), 10.0, walls), -1)
    assert (expected != 0).any(-1).sum() > 1000
    assert torch.equal(got, expected)

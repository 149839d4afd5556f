"""A batch of different layouts (`layout_pool`): each world holds its own procedural plan, drawn afresh at every
reset, and senses, moves and spawns in it exactly as a world of that plan alone does."""

from dataclasses import replace

import pytest
import torch

from qnav.envs.render import render_world
from qnav.sim import ConfigError, World, geometry, make_scenario
from qnav.sim.layouts import grid_of, wall_segments
from qnav.sim.spawn import on_reachable_cells

POOL = make_scenario("dynamic", layout="procedural", layout_seed=40, layout_pool=6, max_steps=15)


def plan_of(world: World, i: int):
    return replace(POOL, layout_seed=POOL.layout_seed + int(world.layout[i]), layout_pool=0)


def alone(world: World, i: int) -> World:
    """A world of world `i`'s plan alone, in world `i`'s state."""
    single = World(plan_of(world, i), 1, seed=0)
    for name in ("robot_pos", "robot_vel", "obj_pos", "obj_vel", "obj_target", "obj_alive", "obj_age", "steps"):
        setattr(single, name, getattr(world, name)[i : i + 1].clone())
    return single


def test_each_world_holds_its_own_plan_and_draws_a_fresh_one_per_episode():
    world = World(POOL, 24, seed=1)
    assert len(set(world.layout.tolist())) > 3
    for i in (0, 5, 17):
        seg_a, seg_e = world.walls_of(i)
        own = torch.tensor(wall_segments(plan_of(world, i)))
        assert torch.equal(seg_a, own[:, :2]) and torch.equal(seg_e, own[:, 2:] - own[:, :2])
    assert world.laser.segments.shape[-2] <= 64  # the generator's plans have 44 to 64 segments
    seen = [world.layout.clone()]
    for _ in range(4):
        world.reset(torch.tensor([True] * 12 + [False] * 12))
        seen.append(world.layout.clone())
    seen = torch.stack(seen)
    assert (seen[:, 12:] == seen[0, 12:]).all()  # the worlds not reset keep theirs
    assert (seen[:, :12] != seen[0, :12]).any(0).float().mean() > 0.5
    assert torch.equal(World(POOL, 24, seed=1).layout, seen[0])  # seeded by the world's generator


def test_a_pools_world_reads_and_moves_as_a_world_of_its_plan_alone():
    world = World(POOL, 16, seed=2)
    actions = torch.randint(0, 4, (16,), generator=torch.Generator().manual_seed(0))
    singles = [alone(world, i) for i in range(16)]
    for i, single in enumerate(singles):
        assert torch.equal(single.sense(), world.sense()[i : i + 1]), i
    world.step(actions)
    for i, single in enumerate(singles):
        single.step(actions[i : i + 1])
        assert torch.allclose(single.robot_pos, world.robot_pos[i : i + 1], atol=1e-5), i
        moved = single.obj_alive & world.obj_alive[i : i + 1]
        assert torch.allclose(single.obj_pos[moved], world.obj_pos[i : i + 1][moved], atol=1e-5), i


def test_the_segments_near_a_circle_push_it_as_all_its_worlds_segments_do():
    """`WorldWalls` tests a circle against the few segments within reach of its cell: the same pushes, exactly."""
    world = World(POOL, 32, seed=8)
    gen = torch.Generator().manual_seed(3)
    pos = torch.rand(32, 400, 2, generator=gen) * torch.tensor([POOL.width, POOL.height])
    step = (torch.rand(32, 400, 2, generator=gen) * 2 - 1) * 2 * POOL.object_speed  # as fast as objects go
    prev = pos - step
    px, py = geometry.segment_push_walls(*pos.unbind(-1), *prev.unbind(-1), POOL.object_radius, world.physics.walls)
    pushed = 0
    for i in range(32):
        seg_a, seg_e = world.walls_of(i)
        full = geometry.segment_push(pos[i], prev[i], POOL.object_radius, seg_a, seg_e)
        assert torch.equal(torch.stack((px[i], py[i]), -1), full), i
        pushed += int((full != 0).any(-1).sum())
    assert pushed > 500  # many circles touch or cross a wall
    assert world.physics.walls.table.shape[-1] <= 12  # instead of up to 64


def test_walking_into_a_wall_of_its_own_plan_stops_the_robot_there():
    world = World(POOL, 16, seed=3)
    for _ in range(60):  # full speed to the left: every robot meets a wall of its own plan
        world.step(torch.zeros(16, dtype=torch.long))
    for i in range(16):
        seg_a, seg_e = world.walls_of(i)
        rel = world.robot_pos[i] - seg_a
        t = ((rel * seg_e).sum(-1) / (seg_e * seg_e).sum(-1)).clamp(0, 1)
        clearance = torch.linalg.vector_norm(rel - t[:, None] * seg_e, dim=-1).min()
        assert clearance >= POOL.robot_radius - 1e-3, i


def test_robots_and_objects_spawn_in_their_own_plans_free_space():
    world = World(POOL, 32, seed=4)
    reach = POOL.object_radius + POOL.spawn_margin
    for i in range(32):
        seg_a, seg_e = world.walls_of(i)
        points = torch.cat((world.robot_pos[i : i + 1], world.obj_pos[i]))
        rel = points[:, None] - seg_a
        t = ((rel * seg_e).sum(-1) / (seg_e * seg_e).sum(-1)).clamp(0, 1)
        distance = torch.linalg.vector_norm(rel - t[..., None] * seg_e, dim=-1).amin(-1)
        assert (distance >= reach - 1e-3).all(), i
        space = World(plan_of(world, i), 1, seed=0).spawn.space
        assert on_reachable_cells(space, points[:, 0], points[:, 1]).all(), i
        assert torch.equal(grid_of(plan_of(world, i)).blocked, world.spawn.space.blocked[world.layout[i]])


def test_the_picture_of_a_pools_world_shows_its_own_walls():
    """Without objects, a pool's world i draws as a world of its plan alone with the robot where i's is."""
    world = World(POOL, 8, seed=9)
    i = next(i for i in range(8) if world.layout[i] != world.layout[0])  # not world 0's plan
    single = World(plan_of(world, i), 1, seed=0)
    single.robot_pos[:] = world.robot_pos[i]
    single.obj_alive[:] = False
    world.obj_alive[i] = False
    assert (render_world(world, i, rays=False) == render_world(single, 0, rays=False)).all()


def test_a_pools_worlds_resume_bit_for_bit():
    actions = torch.randint(0, 4, (40, 8), generator=torch.Generator().manual_seed(1))

    def run(world, actions):
        seen = []
        for action in actions:
            out = world.step(action)
            world.reset(out.terminated | out.truncated)
            seen.append((world.obs.clone(), world.layout.clone()))
        return seen

    world = World(POOL, 8, seed=5)
    run(world, actions[:20])
    saved = world.snapshot()
    rest = run(world, actions[20:])
    resumed = World(POOL, 8, seed=6)
    resumed.restore(saved)
    for (a, la), (b, lb) in zip(rest, run(resumed, actions[20:]), strict=True):
        assert torch.equal(a, b) and torch.equal(la, lb)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"layout_pool": -1}, "layout_pool: must be >= 0, got -1"),
        ({"layout": "office", "layout_pool": 4}, "layout_pool: draws procedural plans"),
        ({"layout": "procedural", "layout_pool": 4, "task": "goal"}, "layout_pool: the goal task plans on one layout"),
    ],
)
def test_bad_pools_are_refused_naming_the_field(overrides, message):
    with pytest.raises(ConfigError, match=message):
        make_scenario("dynamic", **overrides)


@pytest.mark.slow
@pytest.mark.parametrize("batch", [8, 32])
def test_a_compiled_pool_matches_the_eager_pool_across_new_plans(batch):
    """The graphs read the worlds' walls as inputs: a reset's new plans reach them (few worlds: the advance graph
    and the C kernel; many: the robot and object graphs)."""
    eager, fused = World(POOL, batch, seed=7), World(POOL, batch, seed=7, compile=True)
    generator = torch.Generator().manual_seed(2)
    for _ in range(50):
        action = torch.randint(0, 4, (batch,), generator=generator)
        a, b = eager.step(action), fused.step(action)
        assert torch.allclose(a.obs, b.obs, atol=1e-4)
        assert torch.equal(a.caught, b.caught) and torch.equal(a.contacts, b.contacts)
        assert torch.allclose(eager.robot_pos, fused.robot_pos, atol=1e-3)
        done = a.terminated | a.truncated
        eager.reset(done)
        fused.reset(done)
        assert torch.equal(eager.layout, fused.layout)


def test_the_pool_benchmark_times_the_office_one_plan_and_the_pool_in_one_row():
    from qnav.sim import bench

    row = bench.measure_pool(pool=3, batch=4, device="cpu", repeats=1, compile=False, steps=6)
    assert {"office", "one_plan", "pool"} <= row.keys() and all(row[k] > 0 for k in ("office", "one_plan", "pool"))
    assert row["segments"] > len(World(make_scenario("dynamic"), 1).laser.segments)  # the plans' walls, padded
    line = bench.pool_line(3, 4, row)
    assert line.count("|") == bench.POOL_TABLE[-1].count("|") and line.startswith(f"| 3 | {row['segments']} | 4 |")

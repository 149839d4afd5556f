"""The C kernels of the tick's physics and of the spawn rounds (`qnav.sim.native_tick`) give the eager results."""

from functools import partial

import pytest
import torch

from qnav.sim import World, make_scenario, native_tick
from qnav.sim.physics import advance
from qnav.sim.spawn import Spawner, free_pick

pytestmark = pytest.mark.skipif(native_tick.load() is None, reason="no C compiler")

SCENARIOS = {
    "dynamic": ("dynamic", {}),
    "stationary": ("stationary", {}),
    "waterworld": ("waterworld", {}),
    "slide, every reward term": (
        "dynamic",
        {"wall_contact": "slide", "reward": {"idle": -0.1, "safety_penalty": 0.2, "safety_step": 0.05, "wall": -0.3}},
    ),
    "respawn on contact, continuing": ("dynamic", {"obstacle_contact": "respawn", "max_steps": None}),
    "a procedural plan": ("dynamic", {"layout": "procedural", "layout_seed": 3}),
    "a pool of plans, one per world and episode": ("dynamic", {"layout": "procedural", "layout_pool": 8}),
    "a custom layout, slanted walls": (
        "dynamic",
        {"layout": "custom", "walls": [[120.0, 130.0, 310.0, 215.0], [455.5, 60.25, 530.75, 390.5]]},
    ),
}


def _compare(world: World, kernel: native_tick.Advance, action: torch.Tensor) -> tuple:
    """One tick of `world` by the eager physics and by the kernel, compared; the eager results."""
    rand = world._uniform(world.num_worlds, 1 + world.num_objects) if world.physics.waterworld_respawn else None
    inputs = (world.robot_pos, world.robot_vel, action, *world._graph_state(), rand)
    (state, need, events), (state_c, need_c, events_c) = advance(world.physics, *inputs), kernel(*inputs)
    assert torch.equal(need, need_c)
    listed = kernel.respawns()
    if bool(need.any()):
        assert all(torch.equal(a, b) for a, b in zip(need.view(torch.bool).nonzero(as_tuple=True), listed, strict=True))
    else:
        assert listed is None
    for eager, native in zip((*state, *events), (*state_c, *events_c), strict=True):
        assert eager.dtype == native.dtype and eager.shape == native.shape
        if eager.dtype.is_floating_point:  # float32 rounding: the eager norms accumulate differently
            assert torch.equal(eager.isinf(), native.isinf())
            assert torch.allclose(eager, native, rtol=1e-5, atol=1e-5)
        else:
            assert torch.equal(eager, native)
    return state, need, events


def _follow(world: World, state, need, events) -> None:
    """Continue `world` from the eager tick's results, respawns and resets included."""
    world._set_state(state[:4] + tuple(flags.view(torch.bool) for flags in state[4:6]) + state[6:])
    if bool(need.any()):
        world._respawn(need.view(torch.bool).nonzero(as_tuple=True))
    world.reset(events[1] | events[2])


@pytest.mark.parametrize("case", list(SCENARIOS))
def test_the_kernel_ticks_as_the_eager_physics(case):
    name, overrides = SCENARIOS[case]
    world = World(make_scenario(name, **overrides), 64, seed=2)
    assert native_tick.supports(world.physics)
    kernel = native_tick.Advance(world.physics)
    gen = torch.Generator().manual_seed(0)
    for _ in range(120):
        _follow(world, *_compare(world, kernel, torch.randint(0, 4, (64,), generator=gen)))


@pytest.mark.parametrize("name", ["dynamic", "stationary"])
def test_the_broad_phase_misses_no_wall(name):
    """Objects at the walls, in corners, past the border and faster than the cells' growth (these test every
    wall), and robots at full speed into the walls: the pushes are those against every wall (and none where
    objects stand still)."""
    world = World(make_scenario(name), 32, seed=5)
    N = world.num_objects
    kernel = native_tick.Advance(world.physics)
    gen = torch.Generator().manual_seed(1)
    segments = torch.cat((world.seg_a, world.seg_a + world.seg_e))  # wall ends: the corners and door edges
    for t in range(40):
        along = world.seg_a[torch.randint(0, len(world.seg_a), (32, N), generator=gen)]
        pick = torch.rand(32, N, 1, generator=gen)
        ends = segments[torch.randint(0, len(segments), (32, N), generator=gen)]
        at_walls = torch.where(pick < 0.5, along, ends) + (torch.rand(32, N, 2, generator=gen) - 0.5) * 30
        world.obj_pos[:] = at_walls
        speed = 2.5 if t % 2 else 12.0  # past GROW: every wall
        world.obj_vel[:] = (torch.rand(32, N, 2, generator=gen) * 2 - 1) * speed
        world.robot_pos[:] = ends[:, 0] + (torch.rand(32, 2, generator=gen) - 0.5) * 40
        world.robot_vel[:] = (torch.rand(32, 2, generator=gen) * 2 - 1) * 19
        world.obj_alive[:] = True
        _compare(world, kernel, torch.randint(0, 4, (32,), generator=gen))


SPAWNS = {
    "dynamic": ("dynamic", {}),
    "office_goal_dynamic": ("office_goal_dynamic", {}),
    "waterworld": ("waterworld", {}),
    "a procedural plan (a reachable grid)": ("dynamic", {"layout": "procedural", "layout_seed": 3}),
    "a pool of plans": ("dynamic", {"layout": "procedural", "layout_pool": 8}),
}


@pytest.mark.parametrize("name", list(SPAWNS))
def test_the_kernels_spawn_rounds_give_the_exact_answers(name):
    """The same draws and positions as the exact eager rounds, robots, objects and respawns, close calls included."""
    preset, overrides = SPAWNS[name]
    world = World(make_scenario(preset, **overrides), 4, seed=0)
    space = world.spawn.space
    eager = Spawner(space, torch.Generator().manual_seed(9))
    native = Spawner(space, torch.Generator().manual_seed(9), pick_graph=partial(free_pick, space))
    assert native.native is not None
    for n in (1, 7, 64):
        layout = torch.randint(0, world.pool_size, (n,)) if world.pool_size else None
        robots = eager.free(n, 1, space.robot_reach, None, layout=layout).squeeze(1)
        assert torch.equal(robots, native.free(n, 1, space.robot_reach, None, layout=layout).squeeze(1))
        keep_out = torch.stack((robots, robots.flip(-1)), 1)
        for robot in (robots, keep_out):
            objects = eager.free(n, 50, space.object_reach, robot, layout=layout)
            assert torch.equal(objects, native.free(n, 50, space.object_reach, robot, layout=layout))
        assert torch.equal(eager.generator.get_state(), native.generator.get_state())

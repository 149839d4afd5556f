"""The compiled tick (fused ray casting) gives the eager tick's results."""

from functools import partial
from pathlib import Path

import pytest
import torch

from qnav.sim import World, aot, make_scenario, native, sensing
from qnav.sim.world import STATE_FIELDS


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "overrides"), [("dynamic", {}), ("waterworld", {}), ("dynamic", {"obstacle_motion": "social_force"})]
)
def test_compiled_world_matches_eager(name, overrides):
    eager = World(make_scenario(name, **overrides), 16, seed=0)
    fused = World(make_scenario(name, **overrides), 16, seed=0, compile=True)
    gen = torch.Generator().manual_seed(0)
    for _ in range(30):
        action = torch.randint(0, 4, (16,), generator=gen)
        a, b = eager.step(action), fused.step(action)
        assert torch.allclose(a.obs, b.obs, atol=1e-4)
        assert torch.equal(a.caught, b.caught) and torch.equal(a.contacts, b.contacts)
        assert torch.allclose(eager.obj_pos, fused.obj_pos, atol=1e-3)
        done = a.terminated | a.truncated
        eager.reset(done)
        fused.reset(done)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["dynamic", "waterworld"])
def test_single_world_ahead_of_time_tick_matches_eager(name):
    """A single world on the CPU ticks as an AOTInductor package (`qnav.sim.aot`), respawns and resets included."""
    eager = World(make_scenario(name), 1, seed=0)
    fused = World(make_scenario(name), 1, seed=0, compile=True)
    gen = torch.Generator().manual_seed(0)
    for _ in range(200):
        action = torch.randint(0, 4, (1,), generator=gen)
        a, b = eager.step(action), fused.step(action)
        assert torch.allclose(a.obs, b.obs, atol=1e-4)
        assert torch.equal(a.caught, b.caught) and torch.equal(a.contacts, b.contacts)
        assert torch.equal(a.terminated, b.terminated) and torch.equal(a.truncated, b.truncated)
        assert torch.allclose(eager.obj_pos, fused.obj_pos, atol=1e-3)
        if bool(a.terminated | a.truncated):
            eager.reset()
            fused.reset()


def test_the_ahead_of_time_ticks_results_are_nested_as_the_ticks():
    """The package's flat results keep their Nones in place (waterworld's tick reports no overflow)."""
    leaves = [torch.tensor(0), torch.tensor(1), torch.tensor(2), None, torch.tensor(3), torch.tensor(4)]
    results = ((leaves[0], leaves[1]), leaves[2], None, (leaves[4],), leaves[5])
    rebuilt = aot.rebuilder(results)(leaves)
    assert rebuilt == results and rebuilt[0][1] is leaves[1] and rebuilt[4] is leaves[5]


def test_the_packages_and_the_kernel_live_where_inductor_keeps_its_cache(monkeypatch, tmp_path):
    """`aot.cache_dir` finds inductor's cache directory by inductor's own rule, without importing inductor."""
    from torch._inductor.runtime.cache_dir_utils import default_cache_dir

    monkeypatch.delenv("TORCHINDUCTOR_CACHE_DIR", raising=False)
    assert aot.cache_dir() == Path(default_cache_dir()).absolute()
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("TORCHINDUCTOR_CACHE_DIR", "inductor")
    assert aot.cache_dir() == tmp_path / "inductor"
    assert aot.cache_path("dynamic").parent == tmp_path / "inductor" / "qnav_aot"
    assert native.library_path("cc").parent == tmp_path / "inductor" / "qnav_native"


@pytest.mark.slow
def test_compiled_reading_of_crowded_worlds_matches_eager():
    """More objects in the laser's reach than the compiled torch loop's slots: that graph (the few worlds' tick,
    and the reading off the CPU) flags those worlds, which are read again eagerly; the C kernel that many worlds
    read with on the CPU has no slots and reads them right at once."""
    world = World(make_scenario("dynamic"), 8, seed=0, compile=True)
    world.step(torch.zeros(8, dtype=torch.long))
    gen = torch.Generator().manual_seed(1)
    crowd = world.robot_pos[:3, None] + (torch.rand(3, world.num_objects, 2, generator=gen) - 0.5) * 200
    world.obj_pos[:3] = crowd.clamp(15, 485)  # worlds 0-2: about 40 objects in reach, more than the slots
    world.obj_alive[:] = True
    state = world._sensed_objects()
    graph = torch.compile(partial(sensing.sense, world.laser, unroll=True), dynamic=False)
    overflow, reading = graph(*state)
    assert overflow[:3].all() and not overflow[3:].any()
    assert torch.allclose(world._read_again_if_crowded(overflow, reading, lambda: state), world.sense(), atol=1e-5)
    if native.available(world.device, 30):
        assert world.graphs.sense(*state)[0] is None
    assert torch.allclose(world._sense_fused(*state), world.sense(), atol=1e-5)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["dynamic", "stationary"])
def test_compiled_world_matches_eager_at_the_training_batch(name):
    """Training's default path: 128 worlds (separate graphs, the reading by the C kernel on the CPU), a few
    hundred ticks, with some worlds crowded every 50 ticks (past the compiled torch loop's slots)."""
    batch = 128
    eager = World(make_scenario(name), batch, seed=3)
    fused = World(make_scenario(name), batch, seed=3, compile=True)
    gen = torch.Generator().manual_seed(0)
    for t in range(300):
        if t % 50 == 25:  # crowd four worlds: about 40 objects within reach of the robot
            rows = torch.arange(4) + (t // 50) * 8
            crowd = eager.robot_pos[rows, None] + (torch.rand(4, eager.num_objects, 2, generator=gen) - 0.5) * 200
            for world in (eager, fused):
                world.obj_pos[rows] = crowd.clamp(15, 485)
        action = torch.randint(0, 4, (batch,), generator=gen)
        a, b = eager.step(action), fused.step(action)
        assert torch.allclose(a.obs, b.obs, atol=1e-4), t
        for key in ("caught", "contacts", "terminated", "truncated"):
            assert torch.equal(getattr(a, key), getattr(b, key)), (t, key)
        assert torch.allclose(a.reward, b.reward, atol=1e-5) and torch.allclose(a.clearance, b.clearance, atol=1e-3)
        assert torch.allclose(eager.obj_pos, fused.obj_pos, atol=1e-3) and torch.equal(eager.obj_alive, fused.obj_alive)
        done = a.terminated | a.truncated
        eager.reset(done)
        fused.reset(done)


@pytest.mark.slow
@pytest.mark.parametrize(("batch", "guided"), [(1, False), (4, True), (32, False)])
def test_compiled_goal_inputs_match_eager(batch, guided):
    """The goal inputs join the compiled readings outside the graphs: one world (the AOT package), a few with a
    guide (read after it moves the beacon), many (the separate graphs); resets included."""
    from qnav.planning import Guide

    scenario = make_scenario("office_goal_dynamic", sensor={"goal_inputs": True})
    eager, fused = World(scenario, batch, seed=4), World(scenario, batch, seed=4, compile=True)
    if guided:
        for world in (eager, fused):
            world.attach(Guide(world))
    gen = torch.Generator().manual_seed(0)
    for _ in range(150):
        action = torch.randint(0, 4, (batch,), generator=gen)
        a, b = eager.step(action), fused.step(action)
        assert b.obs.shape == (batch, 155) and torch.allclose(a.obs, b.obs, atol=1e-4)
        assert torch.equal(a.terminated, b.terminated) and torch.equal(a.truncated, b.truncated)
        done = a.terminated | a.truncated
        eager.reset(done)
        fused.reset(done)
        assert torch.allclose(eager.obs, fused.obs, atol=1e-4)


@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU")
@pytest.mark.parametrize("compile", [False, True])
def test_cuda_world_matches_the_cpu_world(compile):
    """The worlds on a GPU (eager, or the compiled graphs: one `sensing.sense` graph there) tick as on the CPU
    from the same state: the same events and, within float32 rounding, the same readings. Respawns draw from
    each device's own generator, so each tick starts from the CPU's state and worlds that respawned are left out."""
    cpu = World(make_scenario("dynamic"), 256, seed=0)
    gpu = World(make_scenario("dynamic"), 256, device="cuda", seed=0, compile=compile)
    gen = torch.Generator().manual_seed(0)
    compared = 0
    for t in range(40):
        for name in STATE_FIELDS:
            setattr(gpu, name, getattr(cpu, name).cuda())
        action = torch.randint(0, 4, (256,), generator=gen)
        a, b = cpu.step(action), gpu.step(action.cuda())
        assert torch.equal(a.caught, b.caught.cpu()) and torch.equal(a.contacts, b.contacts.cpu()), t
        calm = (a.caught == 0) & (a.contacts == 0)
        assert torch.allclose(a.obs[calm], b.obs.cpu()[calm], atol=1e-4), t
        compared += int(calm.sum())
        cpu.reset(a.terminated | a.truncated)
    assert compared > 5000

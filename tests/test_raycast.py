"""The laser against a plain float64 Python reference on random worlds (walls, circles, occlusion)."""

import math

import pytest
import torch

from qnav.sim import World, geometry, make_scenario, native, sensing
from qnav.sim.layouts import wall_segments
from qnav.sim.world import STATE_FIELDS

EPS = 1e-3


def reference_ray(p, u, max_range, segments, objects, radius, waterworld):
    """(values of the ray, ambiguous): the first thing the ray from p along u meets, in float64."""
    hits, ambiguous = [], False  # (key, kind, range, vx, vy); kind 0 wall, 1 target, 2 obstacle
    for x1, y1, x2, y2 in segments:
        ex, ey = x2 - x1, y2 - y1
        denom = u[0] * ey - u[1] * ex
        if abs(denom) < 1e-12:
            continue
        rx, ry = x1 - p[0], y1 - p[1]
        t = (rx * ey - ry * ex) / denom
        s = (rx * u[1] - ry * u[0]) / denom
        near_edge = min(abs(s), abs(s - 1)) < 1e-4 or abs(t - max_range) < EPS or abs(t) < EPS
        inside = (0 < t < max_range and 0 < s < 1) if waterworld else (0 < t <= max_range and 0 <= s <= 1)
        if inside:
            hits.append((t, 0, t, 0.0, 0.0))
        if near_edge and (inside or 0 <= s <= 1):
            ambiguous = True
    for cx, cy, is_target, vx, vy in objects:
        qx, qy = cx - p[0], cy - p[1]
        kind = 1 if is_target else 2
        if waterworld:
            perp = abs(u[0] * qy - u[1] * qx)
            upx, upy = qx + perp * u[1], qy - perp * u[0]
            ua = upx / u[0] if abs(u[0]) > abs(u[1]) else upy / u[1]
            if abs(perp - radius) < EPS or abs(ua) < EPS or abs(ua - max_range) < EPS:
                ambiguous = True
            if perp <= radius and 0 < ua < max_range:
                hits.append((ua, kind, math.hypot(upx, upy), vx, vy))
        else:
            along = qx * u[0] + qy * u[1]
            perp2 = qx * qx + qy * qy - along * along
            if abs(math.sqrt(max(perp2, 0)) - radius) < EPS:
                ambiguous = True
            if perp2 <= radius * radius:
                half = math.sqrt(radius * radius - perp2)
                near, far = along - half, along + half
                if abs(near - max_range) < EPS or abs(far) < EPS:
                    ambiguous = True
                if far > 0 and near <= max_range:
                    hits.append((max(near, 0.0), kind, max(near, 0.0), vx, vy))
    values = [1.0, 1.0, 1.0, 0.0, 0.0]
    if hits:
        hits.sort(key=lambda h: (h[0], h[1] != 0))  # walls first on ties
        if len(hits) > 1 and hits[1][0] - hits[0][0] < EPS:
            ambiguous = True
        key, kind, distance, vx, vy = hits[0]
        values[kind] = distance / max_range
        values[3], values[4] = vx, vy
    return values, ambiguous


def random_walls(gen, n, width, height):
    walls = []
    while len(walls) < n:
        x1, x2 = (torch.rand(2, generator=gen) * width).tolist()
        y1, y2 = (torch.rand(2, generator=gen) * height).tolist()
        if math.hypot(x2 - x1, y2 - y1) > 20:
            walls.append([x1, y1, x2, y2])
    return walls


@pytest.mark.parametrize("mode", ["surface", "waterworld"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_laser_matches_float64_reference(mode, seed):
    gen = torch.Generator().manual_seed(seed)
    scenario = make_scenario(
        "dynamic",
        layout="custom",
        walls=random_walls(gen, 6, 300, 300),
        width=300.0,
        height=300.0,
        n_targets=12,
        n_obstacles=12,
        spawn_margin=0.0,
        sensor={"circle_range": mode, "n_rays": 36, "max_range": 150.0, "normalize_velocity": False},
    )
    world = World(scenario, num_worlds=24, seed=seed)
    # dense, overlapping objects anywhere (also around the robot) to exercise occlusion and starting inside
    world.robot_pos = torch.rand(24, 2, generator=gen) * 300
    world.obj_pos = torch.rand(24, 24, 2, generator=gen) * 300
    world.obj_vel = torch.randn(24, 24, 2, generator=gen)
    world.obj_alive = torch.rand(24, 24, generator=gen) < 0.9
    obs = world.sense().double()
    segments = wall_segments(scenario)
    checked = 0
    for b in range(24):
        p = world.robot_pos[b].double().tolist()
        objects = [
            (
                *world.obj_pos[b, i].double().tolist(),
                bool(world.obj_target[b, i]),
                *world.obj_vel[b, i].double().tolist(),
            )
            for i in range(24)
            if world.obj_alive[b, i]
        ]
        for k, u in enumerate(world.ray_dirs.double().tolist()):
            expected, ambiguous = reference_ray(p, u, 150.0, segments, objects, 10.0, mode == "waterworld")
            if ambiguous:
                continue
            got = obs[b, 5 * k : 5 * k + 5].tolist()
            assert got == pytest.approx(expected, abs=2e-4), (b, k, got, expected)
            checked += 1
    assert checked > 0.9 * 24 * 36


def test_observation_layout_and_own_velocity():
    scenario = make_scenario("dynamic", n_targets=0, n_obstacles=0, layout="open")
    world = World(scenario, 1, seed=0)
    world.robot_pos = torch.tensor([[350.0, 250.0]])
    world.robot_vel = torch.tensor([[19.0, -9.5]])
    obs = world.sense()[0]
    assert obs.shape == (152,)
    assert torch.all(obs[:150].reshape(30, 5)[:, :3] == 1.0)  # nothing within 120 in the open box
    assert obs[150:].tolist() == pytest.approx([1.0, -0.5])  # normalised by the terminal speed 19


def test_ray_k_points_at_k_times_12_degrees():
    scenario = make_scenario("dynamic", n_targets=1, n_obstacles=0, layout="open", object_speed=0.0)
    world = World(scenario, 1, seed=0)
    world.robot_pos = torch.tensor([[350.0, 250.0]])
    angle = math.radians(12 * 7)
    world.obj_pos = torch.tensor([[[350 + 60 * math.cos(angle), 250 + 60 * math.sin(angle)]]])
    obs = world.sense()[0, :150].reshape(30, 5)
    hit = (obs[:, 1] < 1).nonzero().squeeze(-1).tolist()
    assert hit == [7]
    assert obs[7, 1].item() == pytest.approx(50 / 120, abs=1e-5)  # surface: 60 - radius 10


@pytest.mark.parametrize("compile", [False, pytest.param(True, marks=pytest.mark.heavy)])
def test_the_beacon_shows_as_a_target_and_hides_nothing_behind_it(compile):
    """An obstacle straight behind the goal task's beacon (the waypoint) reads as without it; a wall hides it."""
    scenario = make_scenario("office_goal_static", layout="open", n_obstacles=1)
    world = World(scenario, 2, seed=0, compile=compile)
    world.robot_pos[:] = torch.tensor([100.0, 250.0])
    world.obj_pos[:, 0] = torch.tensor([50.0, 250.0])  # on ray 15 (pointing left, -x): surface 40 away
    world.goal[:] = torch.tensor([600.0, 250.0])
    world.beacon[0] = torch.tensor([80.0, 250.0])  # world 0: the beacon on that ray, in front (surface 10)
    world.beacon[1] = torch.tensor([600.0, 250.0])  # world 1: out of range
    obs = world.sense()[:, :150].reshape(2, 30, 5)
    ray = obs[:, 15]
    assert ray[0, 1].item() == pytest.approx(10 / 120, abs=1e-5), "the beacon is seen"
    assert ray[0, 2].item() == pytest.approx(40 / 120, abs=1e-5), "and the obstacle behind it"
    assert torch.equal(obs[0, :, [0, 2, 3, 4]], obs[1, :, [0, 2, 3, 4]]), "walls and objects read as without it"
    world.beacon[0] = torch.tensor([-30.0, 250.0])  # behind the wall at x = 0: hidden
    assert world.sense()[0, 15 * 5 + 1].item() == 1.0


@pytest.mark.parametrize("slots", [None, 6])
def test_unrolled_cast_matches_the_batched_cast(slots):
    """The compiled tick's loop over circles (here run eagerly), with or without its slots, finds what the
    batched min does and carries the payload of the circle it hits; worlds with more circles in reach than
    slots are flagged, not silently wrong."""
    gen = torch.Generator().manual_seed(4)
    B, N, max_range, radius = 64, 30, 120.0, 10.0
    origin = torch.rand(B, 2, generator=gen) * 400
    centres = origin[:, None] + (torch.rand(B, N, 2, generator=gen) - 0.5) * torch.linspace(60, 900, B)[:, None, None]
    alive = torch.rand(B, N, generator=gen) < 0.8
    dirs = World.ray_directions(make_scenario("dynamic"))
    payload = (torch.arange(N, dtype=torch.float32).expand(B, N), torch.rand(B, N, generator=gen))
    key, distance, index, value, none = geometry.cast_circles(
        origin, dirs, max_range, centres, radius, alive, False, payload
    )
    got, got_distance, got_index, got_value, overflow = geometry.cast_circles(
        origin, dirs, max_range, centres, radius, alive, False, payload, unroll=True, slots=slots
    )
    assert none is None and (overflow is None) == (slots is None)
    in_reach = (alive & (torch.linalg.vector_norm(centres - origin[:, None], dim=-1) <= max_range + radius + 1)).sum(-1)
    ok = torch.ones(B, dtype=torch.bool) if slots is None else in_reach <= slots
    if slots is not None:
        assert torch.equal(overflow, ~ok) and 0 < ok.sum() < B  # both kinds of world are exercised
    hit = torch.isfinite(key) & ok[:, None]
    assert hit.sum() > 100
    assert torch.equal(got[ok], key[ok])
    assert torch.equal(got_distance[hit], distance[hit])
    assert torch.equal(got_index[hit], index[hit]) and torch.equal(got_value[hit], value[hit])


@pytest.mark.parametrize("strict", [False, True])
def test_unrolled_wall_cast_matches_the_batched_cast(strict):
    """The compiled loop over the walls (here run eagerly) finds the batched cast's nearest wall, within float32
    rounding (a product by 1 / denominator for its division), on random slanted walls."""
    gen = torch.Generator().manual_seed(5)
    walls = torch.tensor(random_walls(gen, 12, 300, 300), dtype=torch.float32)
    seg_a, seg_e = walls[:, :2], walls[:, 2:] - walls[:, :2]
    origin = torch.rand(256, 2, generator=gen) * 300
    dirs = World.ray_directions(make_scenario("dynamic"))
    inv_denom = (1.0 / (dirs[:, 0, None] * seg_e[:, 1] - dirs[:, 1, None] * seg_e[:, 0])).T
    want = geometry.cast_segments(origin, dirs, 150.0, seg_a, seg_e, strict)
    got = geometry.cast_segments_unrolled(
        origin[:, :1], origin[:, 1:], dirs[:, 0], dirs[:, 1], 150.0, torch.cat((seg_a, seg_e), -1), inv_denom, strict
    )
    assert torch.isfinite(want).sum() > 2000
    same = torch.isfinite(want) == torch.isfinite(got)
    assert same.float().mean() > 0.999  # a ray through a wall's very end may fall either way
    assert torch.allclose(got[same & torch.isfinite(want)], want[same & torch.isfinite(want)], rtol=1e-5, atol=1e-4)


@pytest.mark.parametrize("name", ["dynamic", "waterworld", "office_goal_dynamic"])
def test_native_reading_matches_the_eager_reading(name):
    """The C kernel that many worlds read with on the CPU (`qnav.sim.native`) gives the eager torch reading
    within float32 rounding: random states, crowded worlds (more objects in reach than the compiled loop's
    slots), dead objects and, in the goal task, the beacon."""
    if not native.available(torch.device("cpu"), 30):
        pytest.skip("no C compiler")
    world = World(make_scenario(name), 64, seed=3)
    gen = torch.Generator().manual_seed(3)
    for _ in range(20):
        world.step(torch.randint(0, 4, (64,), generator=gen))
    crowd = world.robot_pos[:4, None] + (torch.rand(4, world.num_objects, 2, generator=gen) - 0.5) * 200
    world.obj_pos[:4] = crowd.clamp(15, 485)
    world.obj_alive[4:8] = torch.rand(4, world.num_objects, generator=gen) < 0.5
    state = world._sensed_objects()
    want = sensing.sense(world.laser, *state)[1]
    overflow, got = native.sense(world.laser, *state)
    assert overflow is None and got.shape == want.shape
    assert (want[:, :150] < 1).sum() > 1000  # plenty of hits
    assert torch.allclose(got, want, rtol=0, atol=2.5e-7)


@pytest.mark.parametrize(("name", "batch"), [("dynamic", 1), ("office_goal_dynamic", 4), ("waterworld", 1)])
def test_an_uncompiled_world_with_the_kernels_moves_as_the_torch_world(name, batch):
    """`World(native_kernels=True)`, the Gymnasium envs' path without a build (the reading by `qnav.sim.native`,
    the physics by `qnav.sim.native_tick`): the eager torch world's events, its states and readings within float32
    rounding, through catches, respawns and resets."""
    if not native.available(torch.device("cpu"), 30):
        pytest.skip("no C compiler")
    scenario = make_scenario(name, max_steps=40)
    torch_world, kernel_world = World(scenario, batch, seed=5), World(scenario, batch, seed=5, native_kernels=True)
    assert kernel_world.fused_reading and not torch_world.fused_reading
    gen, ended, caught = torch.Generator().manual_seed(5), 0, 0
    for _ in range(120):
        action = torch.randint(0, 4, (batch,), generator=gen)
        want, got = torch_world.step(action), kernel_world.step(action)
        assert torch.allclose(got.reward, want.reward, atol=1e-5)
        for event in ("terminated", "truncated", "caught", "contacts", "wall_contact", "reached"):
            assert torch.equal(getattr(got, event), getattr(want, event)), event
        assert torch.allclose(got.obs, want.obs, rtol=0, atol=1e-5)
        for field in STATE_FIELDS:
            assert torch.allclose(getattr(kernel_world, field), getattr(torch_world, field), rtol=1e-5, atol=1e-4)
        done = want.terminated | want.truncated
        ended, caught = ended + int(done.sum()), caught + int(want.caught.sum())
        torch_world.reset(done)
        kernel_world.reset(done)
        assert torch.allclose(kernel_world.obs, torch_world.obs, rtol=0, atol=1e-5)
    assert ended >= batch and (caught > 0 or name != "dynamic")


def test_without_a_working_c_compiler_the_worlds_read_with_torch(monkeypatch):
    """A C compiler that fails (or none) leaves the kernel unavailable, and compiled worlds on the torch graphs."""
    monkeypatch.setenv("CC", "/bin/false")
    native.load.cache_clear()
    try:
        assert native.load() is None and not native.available(torch.device("cpu"), 30)
    finally:
        monkeypatch.undo()
        native.load.cache_clear()

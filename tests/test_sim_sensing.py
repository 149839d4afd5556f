"""Sensing as a robot senses: laser range noise, dropped rays and action latency (`sensor.range_noise`,
`sensor.drop_prob`, `action_latency`), off by default, seeded by the world's generator, in every simulator path."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from sim_reference import CASES, PATH, rollout

import qnav
import qnav.cli
from qnav.sim import ConfigError, World, make_scenario, sensing
from qnav.sim.physics import NO_COMMAND

OFF = {"sensor": {"range_noise": 0.0, "drop_prob": 0.0}, "action_latency": 0}


def _compare_with_recorded(case: str, observation_ulps: int = 0, **fields) -> None:
    recorded = np.load(PATH)
    for key, value in rollout(*CASES[case], **fields).items():
        expected = recorded[f"{case}/{key}"]
        if key == "obs" and observation_ulps:
            np.testing.assert_array_max_ulp(value, expected, maxulp=observation_ulps)
        else:
            assert np.array_equal(value, expected), f"{case}: {key} differs from the recorded rollout"


@pytest.mark.parametrize("case", ["dynamic_eager", "waterworld_eager"])
def test_with_the_options_off_the_eager_world_is_the_recorded_rollout(case):
    """Rewards and positions bit for bit; the observations within 2 ulps, since the recording was made on another
    host: on an AVX-512 Xeon torch's eager kernels round a few of the reading's values (34 of 55,632 on dynamic,
    288 of 37,088 on WaterWorld) the other way. Any change of the simulator's rules moves far more than that."""
    _compare_with_recorded(case, observation_ulps=2)
    _compare_with_recorded(case, observation_ulps=2, **OFF)


@pytest.mark.slow
def test_with_the_options_off_the_compiled_world_is_bit_identical_to_the_recorded_rollout():
    _compare_with_recorded("dynamic_compiled", **OFF)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"sensor": {"range_noise": -1.0}}, "sensor.range_noise: must be >= 0"),
        ({"sensor": {"drop_prob": 1.5}}, "sensor.drop_prob: must be in [0, 1], got 1.5"),
        ({"sensor": {"drop_prob": -0.1}}, "sensor.drop_prob: must be in [0, 1], got -0.1"),
        ({"action_latency": -1}, "action_latency: must be >= 0 ticks, got -1"),
    ],
)
def test_bad_values_are_refused_naming_the_field(overrides, message):
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("]", r"\]")):
        make_scenario("dynamic", **overrides)


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("scenario.sensor.range_noise=-2", "sensor.range_noise: must be >= 0"),
        ("scenario.sensor.drop_prob=2", "sensor.drop_prob: must be in [0, 1], got 2"),
        ("scenario.action_latency=-1", "action_latency: must be >= 0 ticks, got -1"),
    ],
)
def test_a_bad_value_on_the_command_line_is_one_line_and_creates_nothing(
    override, message, tmp_path, monkeypatch, capsys
):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    with pytest.raises(SystemExit) as end:
        qnav.cli.main(["evaluate", "policy=random", override])
    err = capsys.readouterr().err
    assert end.value.code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert list(tmp_path.iterdir()) == []


def _reset_pair(B: int = 256, **sensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(exact, perceived) first readings of the same worlds: a reset draws the state, then the laser's errors."""
    exact = World(make_scenario("dynamic"), B, seed=11).obs
    return exact, World(make_scenario("dynamic", sensor=sensor), B, seed=11).obs


def _ranges(obs: torch.Tensor, K: int = 30) -> torch.Tensor:
    return obs[:, : 5 * K].reshape(-1, K, 5)


def test_range_noise_is_gaussian_per_ray_with_the_std_asked_for_in_world_units():
    exact, noisy = _reset_pair(range_noise=3.0)
    a, b = _ranges(exact), _ranges(noisy)
    hit = a[..., :3] < 1
    error = (b[..., :3] - a[..., :3]) * 120
    inside = hit & (b[..., :3] > 0) & (b[..., :3] < 1)  # not clamped
    assert not torch.equal(a, b)
    assert torch.equal(b[..., :3][~hit], a[..., :3][~hit])  # nothing in range stays nothing in range
    assert torch.equal(b[..., 3:], a[..., 3:]) and torch.equal(noisy[:, 150:], exact[:, 150:])  # velocities kept
    assert abs(error[inside].std().item() - 3.0) < 0.15 and abs(error[inside].mean().item()) < 0.15
    assert ((b[..., :3] >= 0) & (b[..., :3] <= 1)).all()


def test_dropped_rays_read_as_nothing_in_range_at_the_probability_asked_for():
    exact, perceived = _reset_pair(drop_prob=0.2)
    a, b = _ranges(exact), _ranges(perceived)
    nothing = torch.tensor([1.0, 1.0, 1.0, 0.0, 0.0])
    dropped = (b != a).any(-1)
    assert (b[dropped] == nothing).all()
    sensed = (a[..., :3] < 1).any(-1)  # a drop shows only on rays that sensed something
    rate = (dropped & sensed).sum() / sensed.sum()
    assert abs(rate.item() - 0.2) < 0.02
    _, blind = _reset_pair(B=4, drop_prob=1.0)
    assert (_ranges(blind) == nothing).all()


def test_perceive_adds_each_rays_error_to_its_hits_and_clamps():
    reading = torch.tensor([[0.5, 1.0, 1.0, 0.0, 0.0, 1.0, 0.2, 1.0, 0.3, -0.4, 0.98, 1.0, 1.0, 0.0, 0.0, 0.7, 0.1]])
    noise, dropped = torch.tensor([[0.1, -0.3, 0.05]]), torch.tensor([[False, True, False]])
    out = sensing.perceive(reading, noise, None)
    expected = [0.6, 1.0, 1.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.3, -0.4, 1.0, 1.0, 1.0, 0.0, 0.0, 0.7, 0.1]
    assert torch.allclose(out, torch.tensor([expected]))
    out = sensing.perceive(reading, None, dropped)
    expected = [0.5, 1.0, 1.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.98, 1.0, 1.0, 0.0, 0.0, 0.7, 0.1]
    assert torch.equal(out, torch.tensor([expected]))


def test_the_action_applied_is_the_one_chosen_k_ticks_earlier():
    k, T, B = 3, 40, 8
    late = World(make_scenario("dynamic", action_latency=k, max_steps=None), B, seed=5)
    now = World(make_scenario("dynamic", max_steps=None), B, seed=5)
    actions = torch.randint(0, 4, (T, B), generator=torch.Generator().manual_seed(0))
    applied = torch.cat((torch.full((k, B), NO_COMMAND), actions[: T - k]))
    assert torch.equal(late.action_queue, torch.full((B, k), NO_COMMAND))
    for chosen, delayed in zip(actions, applied, strict=True):
        a, b = late.step(chosen), now.step(delayed)
        assert torch.equal(a.obs, b.obs) and torch.equal(a.reward, b.reward)
    assert torch.equal(late.action_queue, actions[T - k :].T)
    assert not torch.equal(late.robot_pos, World(make_scenario("dynamic", max_steps=None), B, seed=5).robot_pos)


def test_a_reset_forgets_the_queued_actions_of_its_worlds_only():
    world = World(make_scenario("dynamic", action_latency=2), 4, seed=0)
    world.step(torch.tensor([0, 1, 2, 3]))
    world.step(torch.tensor([1, 1, 1, 1]))
    world.reset(torch.tensor([True, False, False, True]))
    assert world.action_queue.tolist() == [[NO_COMMAND] * 2, [1, 1], [2, 1], [NO_COMMAND] * 2]
    # the first k ticks of an episode apply no command: a robot at rest stays where it started
    start = world.robot_pos[0].clone()
    world.step(torch.tensor([1, 1, 1, 1]))
    assert torch.equal(world.robot_pos[0], start) and torch.equal(world.robot_vel[0], torch.zeros(2))


SENSING = {"sensor": {"range_noise": 2.0, "drop_prob": 0.05}, "action_latency": 2}


def _run(world: World, actions: torch.Tensor) -> list[torch.Tensor]:
    seen = []
    for action in actions:
        out = world.step(action)
        world.reset(out.terminated | out.truncated)
        seen.append(world.obs.clone())
    return seen


def test_the_options_are_seeded_by_the_world_and_resume_bit_for_bit():
    scenario = make_scenario("dynamic", max_steps=20, **SENSING)
    actions = torch.randint(0, 4, (50, 6), generator=torch.Generator().manual_seed(1))
    first, second = World(scenario, 6, seed=3), World(scenario, 6, seed=3)
    assert all(torch.equal(x, y) for x, y in zip(_run(first, actions), _run(second, actions), strict=True))
    assert not torch.equal(World(scenario, 6, seed=4).obs, World(scenario, 6, seed=3).obs)
    whole = World(scenario, 6, seed=3)
    _run(whole, actions[:25])
    saved = whole.snapshot()
    assert "action_queue" in saved
    rest = _run(whole, actions[25:])
    resumed = World(scenario, 6, seed=99)
    resumed.restore(saved)
    assert all(torch.equal(x, y) for x, y in zip(rest, _run(resumed, actions[25:]), strict=True))


@pytest.mark.slow
@pytest.mark.parametrize("batch", [8, 64])
def test_the_compiled_world_senses_and_acts_as_the_eager_world(batch):
    """A few worlds (the advance graph and the C kernel's reading) and many (the training batch's graphs)."""
    scenario = make_scenario("dynamic", max_steps=20, **SENSING)
    eager, fused = World(scenario, batch, seed=2), World(scenario, batch, seed=2, compile=True)
    actions = torch.randint(0, 4, (40, batch), generator=torch.Generator().manual_seed(4))
    for a, b in zip(_run(eager, actions), _run(fused, actions), strict=True):
        assert torch.allclose(a, b, atol=1e-4)
    assert torch.equal(eager.action_queue, fused.action_queue)


def test_the_torchrl_env_steps_the_sensing_options_batched_and_seeded():
    env = qnav.make_env("dynamic", num_envs=4, seed=0, max_steps=9, **SENSING)
    again = qnav.make_env("dynamic", num_envs=4, seed=0, max_steps=9, **SENSING)
    exact = qnav.make_env("dynamic", num_envs=4, seed=0, max_steps=9)
    assert env.world.latency == 2 and env.world.drop_prob == 0.05
    torch.manual_seed(0)
    td = env.rollout(20, break_when_any_done=False)
    torch.manual_seed(0)
    td_again = again.rollout(20, break_when_any_done=False)
    torch.manual_seed(0)
    td_exact = exact.rollout(20, break_when_any_done=False)
    assert torch.equal(td["next", "observation"], td_again["next", "observation"])
    assert not torch.equal(td["observation"][:, 0], td_exact["observation"][:, 0])


def test_the_gymnasium_env_senses_with_noise_and_acts_late():
    make = lambda **fields: gym.make(qnav.GYM_ID, scenario="dynamic", compile_sim=False, **fields).unwrapped
    env = make(**SENSING)
    exact = make()
    obs, _ = env.reset(seed=5)
    clean, _ = exact.reset(seed=5)
    assert env.observation_space.contains(obs) and not np.array_equal(obs, clean)
    start = env.world.robot_pos.clone()
    for _ in range(2):  # latency 2: the first two ticks apply no command
        env.step(1)
    assert torch.equal(env.world.robot_pos, start)
    env.step(1)
    assert not torch.equal(env.world.robot_pos, start)
    again = make(**SENSING)
    assert np.array_equal(again.reset(seed=5)[0], obs)

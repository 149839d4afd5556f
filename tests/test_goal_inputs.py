"""The goal inputs (`sensor.goal_inputs`): the beacon's bearing and distance after the laser's 152 values, in the
world, the envs and the brain file, which refuses a scenario whose inputs differ."""

import json
import math

import gymnasium as gym
import mlflow
import pytest
import torch
from gymnasium.utils.env_checker import check_env

import qnav
from qnav.agents.brain import BrainMismatchError, load_brain, observation_layout, save_brain
from qnav.agents.config import NetworkConfig
from qnav.agents.networks import QNetwork
from qnav.brains import resolve
from qnav.planning import Guide
from qnav.sim import ConfigError, World, make_scenario

WITH_INPUTS = {"sensor": {"goal_inputs": True}}


def test_the_inputs_give_the_bearing_and_distance_of_the_beacon():
    world = World(make_scenario("office_goal_static", **WITH_INPUTS), 3, seed=0)
    assert world.obs.shape == (3, 155)
    length = world.config.sensor.goal_range  # the office's diagonal, about
    assert length == pytest.approx(math.hypot(700, 500), abs=1)
    offset = world.goal - world.robot_pos  # at a reset the beacon is the goal
    bearing = torch.atan2(offset[:, 1], offset[:, 0])
    expected = torch.stack((bearing.cos(), bearing.sin(), offset.norm(dim=-1) / length), -1)
    assert torch.allclose(world.obs[:, 152:], expected, atol=1e-6)
    # by hand: a 3-4-5 triangle (y grows downwards: sin > 0 points down), and a robot on the beacon itself
    world.robot_pos[0], world.beacon[0] = torch.tensor([100.0, 50.0]), torch.tensor([400.0, 450.0])
    world.robot_pos[1] = world.beacon[1]
    inputs = world.sense()[:, 152:]
    assert inputs[0].tolist() == pytest.approx([0.6, 0.8, 500 / length])
    assert inputs[1].tolist() == [0.0, 0.0, 0.0]


def test_the_distance_is_one_length_in_every_world_and_capped_at_one():
    large = World(make_scenario("office_goal_static", width=1400.0, height=1000.0, **WITH_INPUTS), 2, seed=0)
    large.robot_pos[0], large.beacon[0] = torch.tensor([100.0, 100.0]), torch.tensor([400.0, 500.0])
    large.robot_pos[1], large.beacon[1] = torch.tensor([50.0, 50.0]), torch.tensor([1350.0, 950.0])
    inputs = large.sense()[:, 152:]
    assert inputs[0, 2].item() == pytest.approx(500 / large.config.sensor.goal_range)  # as in the office
    assert inputs[1, 2].item() == 1.0  # 1,581 px away: farther than the length reads as it


def test_with_a_guide_the_inputs_point_at_the_waypoint():
    world = World(make_scenario("office_goal_static", **WITH_INPUTS), 4, seed=1)
    guide = Guide(world)
    world.attach(guide)
    for _ in range(20):
        world.step(torch.randint(0, 4, (4,)))
        offset = guide.waypoint - world.robot_pos
        distance = offset.norm(dim=-1, keepdim=True)
        assert torch.allclose(world.obs[:, 152:154], offset / distance, atol=1e-5)
        assert torch.allclose(world.obs[:, 154:], distance / world.config.sensor.goal_range, atol=1e-6)
        assert (distance <= guide.lookahead + guide.grid.resolution).all()  # the waypoint, not the far goal


def test_the_default_layout_is_the_papers_and_the_inputs_change_only_what_follows_it():
    plain, extended = (World(make_scenario("office_goal_dynamic", **o), 8, seed=2) for o in ({}, WITH_INPUTS))
    assert plain.obs.shape == (8, 152) and make_scenario("office_goal_dynamic").sensor.extras == ()
    for _ in range(30):
        action = torch.randint(0, 4, (8,))
        a, b = plain.step(action), extended.step(action)
        assert torch.equal(a.obs, b.obs[:, :152]) and torch.equal(a.reward, b.reward)
        done = a.terminated | a.truncated
        plain.reset(done)
        extended.reset(done)
    for name in ("dynamic", "stationary", "waterworld"):  # the shipped brains' layout is still a default scenario's
        shipped = json.loads((resolve(f"pretrained:{name}") / "brain.json").read_text())["observation"]
        assert shipped.pop("extras", []) == []  # brains from before the goal inputs do not record them
        assert shipped == {k: v for k, v in observation_layout(make_scenario(name)).items() if k != "extras"}


def test_the_inputs_need_the_goal_task():
    with pytest.raises(ConfigError, match=r"sensor\.goal_inputs: needs task: goal"):
        make_scenario("dynamic", **WITH_INPUTS)


def test_the_gymnasium_space_grows_by_the_inputs_and_passes_the_checker():
    env = gym.make(qnav.GYM_ID, scenario="office_goal_dynamic", **WITH_INPUTS)
    space = env.observation_space
    plain = gym.make(qnav.GYM_ID, scenario="office_goal_dynamic").observation_space
    assert space.shape == (155,) and plain.shape == (152,) and (space.low[:152] == plain.low).all()
    assert space.low[152:].tolist() == [-1, -1, 0] and space.high[152:].tolist() == [1, 1, 1]
    check_env(env.unwrapped)
    obs, _ = env.reset(seed=3)
    for _ in range(50):
        assert space.contains(obs)
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            obs, _ = env.reset()


def test_the_torchrl_env_carries_the_inputs():
    env = qnav.make_env("office_goal_static", num_envs=2, seed=0, **WITH_INPUTS)
    assert env.observation_spec["observation"].shape == (2, 155)
    steps = env.rollout(3, break_when_any_done=False)
    assert steps["next", "observation"].shape == (2, 3, 155)
    assert torch.equal(steps["next", "observation"][:, -1], env.world.obs)


def test_a_brain_records_its_inputs_and_refuses_a_scenario_without_them(tmp_path):
    scenario = make_scenario("office_goal_static", **WITH_INPUTS)
    save_brain(tmp_path, QNetwork(NetworkConfig(hidden=[8]), 155), scenario)
    layout = json.loads((tmp_path / "brain.json").read_text())["observation"]
    assert layout["obs_dim"] == 155 and layout["extras"] == ["beacon_cos", "beacon_sin", "beacon_distance"]
    brain = load_brain(tmp_path)
    brain.check_compatible(make_scenario("office_goal_dynamic", **WITH_INPUTS))
    with pytest.raises(BrainMismatchError, match=r"trained with scenario\.sensor\.goal_inputs=true") as refused:
        brain.check_compatible(make_scenario("office_goal_static"))
    assert "obs_dim: brain 155 vs scenario 152" in str(refused.value) and "distance_scale" not in str(refused.value)
    brain.check_compatible(make_scenario("office_goal_static", width=800.0, **WITH_INPUTS))  # same length
    other = {"sensor": {"goal_inputs": True, "goal_range": 1000.0}}
    with pytest.raises(BrainMismatchError, match="distance_scale"):  # the distance means another length
        brain.check_compatible(make_scenario("office_goal_static", **other))
    with pytest.raises(BrainMismatchError, match=r"trained with scenario\.sensor\.goal_range=860\.0\)"):
        brain.check_compatible(make_scenario("office_goal_static", **other))


def test_a_brain_without_the_inputs_refuses_a_scenario_with_them(tmp_path):
    save_brain(tmp_path, QNetwork(NetworkConfig(hidden=[8]), 152), make_scenario("office_goal_static"))
    with pytest.raises(BrainMismatchError, match=r"extras: brain \[\] vs scenario .*goal_inputs=false"):
        load_brain(tmp_path).check_compatible(make_scenario("office_goal_static", **WITH_INPUTS))
    load_brain("pretrained:dynamic").check_compatible(make_scenario("dynamic"))  # brains from before the field


@pytest.mark.slow
def test_a_brain_trained_with_the_inputs_evaluates_with_them_and_is_refused_without(tmp_path, run_qnav):
    store = f"tracking.tracking_uri={run_qnav.store}"
    trained = run_qnav.train(
        "scenario=office_goal_static",
        "scenario.sensor.goal_inputs=true",
        "planner.mode=waypoint",
        f"hydra.run.dir={tmp_path / 'train'}",
    )
    assert trained.returncode == 0, trained.stderr[-3000:]
    brain = tmp_path / "train" / "brain"
    assert json.loads((brain / "brain.json").read_text())["observation"]["obs_dim"] == 155
    tiny = ["num_envs=4", "steps=60", "seeds=[0]", "scenario.max_steps=80", "progress=false", store]
    inputs = ("scenario.sensor.goal_inputs=true", f"hydra.run.dir={tmp_path / 'fits'}")
    fits = run_qnav("evaluate", "scenario=office_goal_dynamic", *inputs, f"brain={brain}", *tiny)
    assert fits.returncode == 0, fits.stderr[-3000:]
    assert (tmp_path / "fits" / "episodes.csv").exists()
    # the goal task on a robot's map of another size (the apartment's): the office brain, shielded by the window
    apartment = ("scenario.layout=map", "scenario.map=apartment", "planner.mode=shield", inputs[0])
    mapped = run_qnav("evaluate", "scenario=office_goal_dynamic", *apartment, f"brain={brain}", *tiny)
    assert mapped.returncode == 0, mapped.stderr[-3000:]
    assert "brain+shield" in mapped.stdout and "| success_rate |" in mapped.stdout
    mlflow.set_tracking_uri(run_qnav.store)
    before = len(mlflow.search_runs(search_all_experiments=True, output_format="list"))
    refused = run_qnav(
        "evaluate", "scenario=office_goal_dynamic", f"brain={brain}", *tiny, f"hydra.run.dir={tmp_path / 'no'}"
    )
    assert refused.returncode == 2 and "Traceback" not in refused.stderr
    assert refused.stderr.strip().splitlines() == [refused.stderr.strip()] and "goal_inputs=true" in refused.stderr
    assert len(mlflow.search_runs(search_all_experiments=True, output_format="list")) == before
    assert not (tmp_path / "no").exists()

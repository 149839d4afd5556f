"""The TorchRL and Gymnasium adapters pass their ecosystems' checkers and step the same simulator."""

import types
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from torchrl.envs.utils import check_env_specs

import qnav
from qnav.envs.gym_env import NavigationVectorEnv
from qnav.envs.render import render_world
from qnav.sim import native


@pytest.mark.parametrize("name", ["stationary", "dynamic", "waterworld"])
def test_torchrl_env_specs(name):
    env = qnav.make_env(name, num_envs=4, seed=0)
    check_env_specs(env)
    assert set(env.full_done_spec.keys()) == {"done", "terminated", "truncated"}
    assert env.observation_spec["observation"].shape == (4, 152)


def test_torchrl_env_auto_resets_finished_worlds():
    env = qnav.make_env("stationary", num_envs=3, seed=0, max_steps=7)
    td = env.rollout(20, break_when_any_done=False)
    truncated = td["next", "truncated"].squeeze(-1)
    assert truncated[:, 6].all() and truncated[:, 13].all() and not truncated[:, 7].any()
    # the step after a truncation starts from a fresh episode: its observation is the reset one
    assert not torch.equal(td["observation"][:, 7], td["next", "observation"][:, 6])


def test_torchrl_env_overrides_reach_the_world():
    env = qnav.make_env("dynamic", num_envs=2, n_obstacles=40, sensor={"n_rays": 16})
    assert env.world.num_objects == 65 and env.observation_spec["observation"].shape == (2, 82)


@pytest.mark.parametrize("name", ["stationary", "dynamic", "waterworld"])
def test_gymnasium_env_passes_check_env(name):
    env = gym.make(qnav.GYM_ID, scenario=name, compile_sim=False)
    check_env(env.unwrapped, skip_render_check=False)
    obs, _ = env.reset(seed=5)
    again, _ = env.reset(seed=5)
    assert obs.shape == (152,) and np.array_equal(obs, again)


def test_gym_and_torchrl_step_the_same_world():
    gym_env = gym.make(qnav.GYM_ID, scenario="dynamic", compile_sim=False).unwrapped
    gym_env.reset(seed=1)
    env = qnav.make_env("dynamic", num_envs=1)
    td = env.reset()
    env.world.generator.set_state(gym_env.world.generator.get_state())
    for name in (
        "robot_pos",
        "robot_vel",
        "obj_pos",
        "obj_vel",
        "obj_target",
        "obj_alive",
        "obj_age",
        "steps",
        "clock",
    ):
        setattr(env.world, name, getattr(gym_env.world, name).clone())
    for action in [0, 1, 1, 2, 3, 3, 0]:
        obs, reward, *_ = gym_env.step(action)
        td["action"] = torch.tensor([action])
        td = env.step(td)["next"].clone()
        assert np.allclose(obs, td["observation"][0].numpy()) and reward == td["reward"].item()


def test_still_and_moving_presets_share_one_space_with_no_zero_width_bound():
    still, moving = (NavigationVectorEnv(1, name).single_observation_space for name in ("stationary", "dynamic"))
    assert still == moving and (still.high > still.low).all()


def test_vector_env_autoresets_in_the_same_step():
    env = NavigationVectorEnv(3, "stationary", max_steps=4)
    obs, _ = env.reset(seed=0)
    for _ in range(4):
        obs, reward, terminated, truncated, info = env.step(np.zeros(3, dtype=np.int64))
    assert truncated.all() and info["_final_obs"].all() and obs.shape == (3, 152)


def test_render_shows_walls_objects_and_robot():
    env = qnav.make_env("stationary", num_envs=1, seed=0)
    image = render_world(env.world)
    assert image.shape == (501, 701, 3) and image.dtype == np.uint8
    colours = {tuple(c) for c in image.reshape(-1, 3)[::7]}
    assert {(40, 90, 230), (220, 40, 40), (30, 160, 60), (40, 40, 40)} <= colours


@pytest.mark.parametrize("name", ["stationary", "dynamic", "waterworld"])
def test_observations_stay_in_the_declared_space(name):
    env = NavigationVectorEnv(32, name)
    obs, _ = env.reset(seed=3)
    space = env.single_observation_space
    for _ in range(60):
        obs, *_ = env.step(env.action_space.sample())
        assert all(space.contains(o) for o in obs)


def test_make_vec_gives_the_batched_world_seeded_like_gymnasium():
    envs = gym.make_vec(qnav.GYM_ID, num_envs=8, vectorization_mode="vector_entry_point", scenario="stationary")
    assert isinstance(envs.unwrapped, NavigationVectorEnv) and envs.num_envs == 8
    assert envs.metadata["autoreset_mode"] is gym.vector.AutoresetMode.SAME_STEP
    first, _ = envs.reset(seed=3)
    again, _ = envs.reset(seed=3)
    other, _ = envs.reset(seed=4)
    assert first.shape == (8, 152) and np.array_equal(first, again) and not np.array_equal(first, other)


def test_unknown_keywords_are_type_errors_so_torchrl_gym_env_works():
    from torchrl.envs import GymEnv

    with pytest.raises(TypeError, match="frameskip"):
        gym.make(qnav.GYM_ID, frameskip=4)
    # TorchRL passes frameskip, and retries without it
    env = GymEnv(qnav.GYM_ID, scenario="stationary", max_steps=20, compile_sim=False)
    check_env_specs(env)
    env.set_seed(0)
    assert env.rollout(30)["next", "done"].any()  # episodes of 20 ticks end (a contact, or truncated) inside 30


def test_torchrl_gym_wrapper_over_the_vector_env():
    from torchrl.envs import GymWrapper

    env = GymWrapper(NavigationVectorEnv(4, "stationary", max_steps=10))
    check_env_specs(env)
    assert env.batch_size == torch.Size([4]) and env.rollout(12)["next", "done"].any()


def test_sb3_vec_env_steps_the_batch_and_resets_like_sb3_expects():
    from qnav.envs.sb3_env import NavigationSB3VecEnv

    env = NavigationSB3VecEnv(4, "stationary", max_steps=5)
    env.seed(7)
    first = env.reset()
    env.seed(7)
    assert np.array_equal(first, env.reset()) and first.shape == (4, 152)
    for _ in range(5):
        obs, reward, done, infos = env.step(np.zeros(4, dtype=np.int64))
    assert done.all() and reward.dtype == np.float32
    assert all(info["TimeLimit.truncated"] and info["terminal_observation"].shape == (152,) for info in infos)
    assert not np.array_equal(obs, np.stack([i["terminal_observation"] for i in infos]))  # already reset


@pytest.mark.slow  # a few thousand PPO steps on 16 eager worlds: about half a minute
def test_sb3_ppo_trains_on_the_batched_world():
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    from qnav.envs.sb3_env import NavigationSB3VecEnv

    env = VecMonitor(NavigationSB3VecEnv(16, "dynamic", max_steps=100))
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=256, seed=0, verbose=0).learn(8192)
    assert len(model.ep_info_buffer) >= 16 and model.num_timesteps >= 8192  # whole episodes were played
    actions, _ = model.predict(env.reset(), deterministic=True)
    assert actions.shape == (16,) and set(actions.tolist()) <= {0, 1, 2, 3}


def test_make_vec_follows_the_vector_api_seed_lists_reset_mask_final_info_time_limit():
    envs = gym.make_vec(qnav.GYM_ID, num_envs=4, scenario="stationary", max_episode_steps=5)
    eager = {"compile_sim": False}
    assert envs.spec.max_episode_steps == 5 and gym.make(qnav.GYM_ID, **eager).spec.max_episode_steps == 1000
    assert gym.make(qnav.GYM_ID, scenario="waterworld", **eager).spec.max_episode_steps is None  # continuing
    obs, _ = envs.reset(seed=[5, 6, 7, 8])
    single, _ = gym.make(qnav.GYM_ID, scenario="stationary", compile_sim=False).reset(seed=7)
    assert np.array_equal(obs[2], single)  # world i starts as a single env seeded with seeds[i]
    assert np.array_equal(envs.reset(seed=[5, 6, 7, 8])[0], obs)
    with pytest.raises(ValueError, match="a list of 4 seeds"):
        envs.reset(seed=[1, 2])
    for _ in range(5):
        last, _, _, truncated, info = envs.step(np.zeros(4, dtype=np.int64))
    assert truncated.all() and info["_final_info"].all() and info["final_info"]["_caught"].all()
    assert info["final_obs"].shape == (4, 152)
    kept = envs.reset(options={"reset_mask": np.array([True, False, False, True])})[0]
    assert [np.array_equal(a, b) for a, b in zip(kept, last, strict=True)] == [False, True, True, False]
    with pytest.raises(TypeError, match="reset_mask"):
        envs.reset(options={"reset_mask": [True, False, False, True]})


def test_sb3_make_vec_env_from_the_id_is_one_batch_with_episode_records():
    from stable_baselines3.common.vec_env import VecMonitor

    from qnav.envs.sb3_env import NavigationSB3VecEnv, make_vec_env

    env = make_vec_env(qnav.GYM_ID, n_envs=4, seed=7, env_kwargs={"scenario": "stationary", "max_steps": 5})
    assert isinstance(env, VecMonitor) and isinstance(env.venv, NavigationSB3VecEnv) and env.num_envs == 4
    env.reset()
    for _ in range(5):
        _, _, done, infos = env.step(np.zeros(4, dtype=np.int64))
    assert done.all() and all(info["episode"]["l"] == 5 for info in infos)
    with pytest.raises(ValueError, match="env_id"):
        make_vec_env("CartPole-v1", n_envs=2)


def test_the_default_single_env_compiles_where_the_package_is_built_and_says_so(monkeypatch, tmp_path, capsys):
    from qnav.envs import gym_env

    package = tmp_path / "tick.pt2"
    monkeypatch.setattr(gym_env.aot, "cache_path", lambda key: package)
    scenario = gym_env.make_scenario("dynamic")
    if native.available(torch.device("cpu"), 30):  # no package: uncompiled, the C kernels' tick, nothing to say
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            assert gym_env.ticks_natively(gym_env.single_world(scenario, "cpu", None))
    made, torch_ops = [], types.SimpleNamespace(fused_reading=False)  # a world the kernels could not run
    monkeypatch.setattr(
        gym_env, "World", lambda scenario, b, device, seed, compile, **_: made.append(compile) or torch_ops
    )
    with pytest.warns(UserWarning, match="steps this world as eager torch ops"):
        gym_env.single_world(scenario, "cpu", None)  # a warning names compile_sim=True
    gym_env.single_world(scenario, "cpu", True)  # builds it: the build says so, and how long it usually takes
    assert "building the compiled tick of scenario 'dynamic'" in capsys.readouterr().err
    package.write_bytes(b"")
    gym_env.single_world(scenario, "cpu", None)  # built: the default compiles
    gym_env.single_world(scenario, "cpu", False)
    assert made == [False, True, True, False]


def test_a_compiling_vector_env_says_so_and_how_long_it_took(monkeypatch, capsys):
    from qnav.envs import gym_env

    eager = gym_env.World  # the compile itself is the slow tests'; here its messages
    monkeypatch.setattr(gym_env, "World", lambda *args, compile, **kwargs: eager(*args, compile=False, **kwargs))
    envs = gym.make_vec(qnav.GYM_ID, num_envs=4, scenario="stationary", compile_sim=True)
    said = capsys.readouterr().err
    assert "compiling the simulator for 4 worlds of scenario 'stationary'" in said and "1-1.5 minutes" in said
    envs.reset(seed=0)
    envs.step(np.zeros(4, dtype=np.int64))
    envs.step(np.zeros(4, dtype=np.int64))
    assert capsys.readouterr().err.count("qnav: compiled in") == 1  # after the first step, which builds the tick
    gym.make_vec(qnav.GYM_ID, num_envs=4, scenario="stationary").step(np.zeros(4, dtype=np.int64))
    assert capsys.readouterr().err == ""  # eager: nothing to say


@pytest.mark.slow  # 16,000 env-steps of DQN: about a minute
def test_a_cleanrl_style_dqn_trains_on_make_vec_unchanged():
    import ast
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "examples" / "cleanrl_dqn.py"
    flags = "--num-envs 16 --total-timesteps 16000 --learning-starts 2000 --max-episode-steps 100 --scenario stationary"
    ran = subprocess.run([sys.executable, str(script), *flags.split()], capture_output=True, text=True, timeout=600)
    assert ran.returncode == 0, ran.stderr[-2000:]
    summary = ast.literal_eval(ran.stdout.strip().splitlines()[-1])
    assert summary["episodes"] >= 16 * 9  # every world's 100-step episodes end, and RecordEpisodeStatistics saw them
    assert np.isfinite(summary["loss"]) and summary["loss"] > 0

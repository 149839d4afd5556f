"""`qnav bench`: env-steps per second of the raw simulator (with its reading's cost beside the eager torch
reference's: `qnav.sim.bench`), the TorchRL env and (one robot) the Gymnasium env, and of each client library's
batched path against the raw simulator at the same B; medians of repeats."""

from __future__ import annotations

import contextlib
import platform
import statistics
import time
from collections.abc import Callable
from datetime import date

import gymnasium as gym
import numpy as np
import torch

from qnav import GYM_ID
from qnav.cli.app import hydra_app, run_dir
from qnav.cli.schema import BenchConfig
from qnav.envs.torchrl_env import NavigationEnv
from qnav.sim import World, make_scenario
from qnav.sim import bench as sim_bench


def _time_env(env: NavigationEnv, actions: torch.Tensor) -> float:
    td = env.reset()
    start = time.perf_counter()
    for action in actions:
        td["action"] = action
        _, td = env.step_and_maybe_reset(td)
    if env.device.type == "cuda":
        torch.cuda.synchronize()
    return time.perf_counter() - start


def _time_gym(env: gym.Env, actions: list[int]) -> float:
    """Seconds for len(actions) steps of one Gymnasium env with resets, as a Gymnasium training loop runs it."""
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return time.perf_counter() - start


def measure_gym(cfg: BenchConfig, scenario: str, steps: int) -> tuple[float, float]:
    """(steps/s, seconds to start) of `gym.make("qnav/Navigation-v0")`: the start is making it and its first
    `steps` steps, which compile the tick's graphs and meet the respawn path."""
    actions = torch.randint(0, 4, (steps,), generator=torch.Generator().manual_seed(0)).tolist()
    start = time.perf_counter()
    env = gym.make("qnav/Navigation-v0", scenario=scenario, compile_sim=cfg.compile, device=cfg.device)
    env.reset(seed=0)
    _time_gym(env, actions)
    started = time.perf_counter() - start
    return steps / statistics.median(_time_gym(env, actions) for _ in range(cfg.repeats)), started


def measure(cfg: BenchConfig, scenario: str, batch: int) -> dict[str, float]:
    steps = max(cfg.min_steps, min(cfg.max_steps, cfg.env_steps // batch))
    row = {}
    if cfg.gym and batch == 1:  # first, so that its start includes building the graphs (from inductor's cache)
        row["gym"], row["gym_start"] = measure_gym(cfg, scenario, steps)
    actions = torch.randint(0, 4, (steps, batch), device=cfg.device)
    world = World(make_scenario(scenario), batch, device=cfg.device, seed=0, compile=cfg.compile)
    row["sim"] = sim_bench.measure_sim(world, steps, cfg.repeats)
    row["reading_us"], row["eager_reading_us"] = sim_bench.measure_reading(world, cfg.repeats)
    if cfg.torchrl:
        env = NavigationEnv(make_scenario(scenario), batch, device=cfg.device, seed=0, compile_sim=cfg.compile)
        _time_env(env, actions[:5])
        row["torchrl"] = batch * steps / statistics.median(_time_env(env, actions) for _ in range(cfg.repeats))
    return row


# ---- the clients' batched paths: what a Gymnasium, SB3 or TorchRL user constructs, at the simulator's B

CLIENTS = ("gymnasium", "sb3", "torchrl_gym")


def _time_numpy(env, actions: np.ndarray) -> float:
    """Seconds for len(actions) steps of a Gymnasium vector env or an SB3 VecEnv (finished worlds reset inside)."""
    start = time.perf_counter()
    for action in actions:
        env.step(action)
    return time.perf_counter() - start


def _time_tensordict(env, actions: torch.Tensor) -> float:
    """Seconds for len(actions) steps of a TorchRL env over a Gymnasium vector env, reset as a collector does."""
    td = env.reset()
    start = time.perf_counter()
    for action in actions:
        td["action"] = action
        _, td = env.step_and_maybe_reset(td)
    return time.perf_counter() - start


def client_paths(cfg: BenchConfig, scenario: str, batch: int) -> dict[str, tuple[object, Callable]]:
    """Each client's batched constructor of `batch` worlds, started, with its timer; those installed."""
    made = dict(scenario=scenario, compile_sim=cfg.compile, device=cfg.device)
    envs = gym.make_vec(GYM_ID, num_envs=batch, **made)
    envs.reset(seed=0)
    paths = {"gymnasium": (envs, _time_numpy)}
    with contextlib.suppress(ImportError):  # qnav[sb3]
        from qnav.envs.sb3_env import make_vec_env

        vec_env = make_vec_env(GYM_ID, n_envs=batch, seed=0, env_kwargs=made)
        vec_env.reset()
        paths["sb3"] = (vec_env, _time_numpy)
    with contextlib.suppress(ImportError):  # qnav[torchrl]
        from torchrl.envs import GymWrapper

        paths["torchrl_gym"] = (
            GymWrapper(gym.make_vec(GYM_ID, num_envs=batch, **made), categorical_action_encoding=True),
            _time_tensordict,
        )
    return paths


def measure_clients(cfg: BenchConfig, scenario: str, batch: int) -> dict[str, float]:
    """env-steps/s of the raw simulator and of each client's batched path (`client_paths`) on the same actions,
    timed in turn within each repeat, so that a change in the machine's load moves all of them alike."""
    steps = max(cfg.min_steps, min(cfg.max_steps, cfg.env_steps // batch))
    actions = torch.randint(0, 4, (steps, batch), generator=torch.Generator().manual_seed(0))
    # the simulator as the Gymnasium envs run it (eager: the C kernel's reading, as compiled worlds read)
    world = World(make_scenario(scenario), batch, device=cfg.device, seed=0, compile=cfg.compile, native_kernels=True)
    paths = {"sim": (world, sim_bench.time_world), **client_paths(cfg, scenario, batch)}
    given = {
        name: actions if timer in (sim_bench.time_world, _time_tensordict) else actions.numpy()
        for name, (_, timer) in paths.items()
    }
    for name, (env, timer) in paths.items():
        timer(env, given[name][:5])  # warm-up (and compilation)
    seconds: dict[str, list[float]] = {name: [] for name in paths}
    for _ in range(cfg.repeats):
        for name, (env, timer) in paths.items():
            seconds[name].append(timer(env, given[name]))
    return {name: batch * steps / statistics.median(times) for name, times in seconds.items()}


def client_line(scenario: str, batch: int, row: dict[str, float]) -> str:
    """A row of the clients' table: each path's env-steps/s and its ratio to the raw simulator's, timed beside it."""
    cells = [f"{row[n]:,.0f} ({row[n] / row['sim']:.2f})" if n in row else "" for n in CLIENTS]
    return f"| {scenario} | {batch} | {row['sim']:,.0f} | " + " | ".join(cells) + " |"


CLIENTS_TABLE = [
    "",
    "The clients' batched paths, env-steps/s (their ratio to the raw simulator at the same B, timed in turn with it):",
    "",
    "| preset | B | sim | Gymnasium `gym.make_vec(id, num_envs=B)` "
    "| SB3 `qnav.envs.sb3_env.make_vec_env(id, n_envs=B)` | TorchRL `GymWrapper(gym.make_vec(id, num_envs=B))` |",
    "|---|---:|---:|---:|---:|---:|",
]


@hydra_app("bench")
def main(cfg: BenchConfig) -> None:
    torch.set_num_threads(cfg.threads)
    header = (
        "| preset | B | sim env-steps/s | TorchRL env-steps/s | TorchRL / sim | Gymnasium steps/s (start) |\n"
        "|---|---:|---:|---:|---:|---:|"
    )
    lines = [
        f"Measured {date.today()} on {platform.machine()} ({platform.processor() or 'cpu'}), device {cfg.device}, "
        f"{cfg.threads} thread(s), compile={cfg.compile}, torch {torch.__version__}; medians of {cfg.repeats}.",
        "",
        header,
    ]
    print("\n".join(lines), flush=True)
    clients, readings = [], []
    for scenario in cfg.scenarios:
        for batch in cfg.batch_sizes:
            row = measure(cfg, scenario, batch)
            line = f"| {scenario} | {batch} | {row['sim']:,.0f} |"
            line += f" {row['torchrl']:,.0f} | {row['torchrl'] / row['sim']:.2f} |" if "torchrl" in row else " | |"
            line += f" {row['gym']:,.0f} ({row['gym_start']:.0f} s) |" if "gym" in row else " |"
            lines.append(line)
            print(line, flush=True)
            readings.append(sim_bench.reading_line(scenario, batch, row))
            if cfg.clients and batch > 1:
                clients.append(client_line(scenario, batch, measure_clients(cfg, scenario, batch)))
    print("\n".join([*sim_bench.READING_TABLE, *readings]), flush=True)
    lines += [*sim_bench.READING_TABLE, *readings]
    if clients:
        print("\n".join([*CLIENTS_TABLE, *clients]), flush=True)
        lines += [*CLIENTS_TABLE, *clients]
    (run_dir() / cfg.output).write_text("\n".join(lines) + "\n")

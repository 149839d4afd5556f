"""The simulator's speed with torch alone: `python -m qnav.sim.bench [--device cuda] [--batch-sizes ...]`.

Env-steps per second of `World` with a random policy and per-world auto-reset, as a collector runs it, and the
laser's reading on its own: the path the worlds use (on the CPU the C kernel of `qnav.sim.native`) beside the
eager torch reading that tests/test_raycast.py checks against a float64 reference. It imports nothing beyond
torch and `qnav.sim`, so a machine with its own torch (a GPU host) runs it from the working tree. `qnav bench`
prints the same figures beside the TorchRL and Gymnasium envs'. `--pool P` adds a batch of different layouts
(`layout_pool`: each world its own procedural plan, drawn per episode) against `dynamic`, timed in turns in one
process, since on a loaded host only such a ratio means much, beside every world in one of its plans.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from torch import Tensor

from qnav.sim import World, make_scenario, sensing


def synchronize(device: torch.device) -> None:
    """Wait for the device's queued work, so that a timer reads the work done."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def time_world(world: World, actions: Tensor) -> float:
    """Seconds for len(actions) steps with per-world auto-reset, as a collector would run it."""
    synchronize(world.device)
    start = time.perf_counter()
    for action in actions:
        out = world.step(action)
        done = out.terminated | out.truncated
        if bool(done.any()):
            world.reset(done)
    synchronize(world.device)
    return time.perf_counter() - start


def steps_for(batch: int, env_steps: int = 100_000, least: int = 20, most: int = 2000) -> int:
    """Ticks per measurement: about `env_steps` env-steps, within [least, most]."""
    return max(least, min(most, env_steps // batch))


def measure_sim(world: World, steps: int, repeats: int) -> float:
    """Env-steps per second of `world` (median of `repeats`), after a warm-up that builds its graphs."""
    actions = torch.randint(0, 4, (steps, world.num_worlds), device=world.device)
    time_world(world, actions[:5])
    return world.num_worlds * steps / statistics.median(time_world(world, actions) for _ in range(repeats))


def _seconds_per_call(fn, repeats: int, device: torch.device, calls: int = 10) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        synchronize(device)
        start = time.perf_counter()
        for _ in range(calls):
            fn()
        synchronize(device)
        times.append((time.perf_counter() - start) / calls)
    return statistics.median(times)


def measure_reading(world: World, repeats: int) -> tuple[float, float]:
    """(the worlds' own reading, the eager torch reading) of the current state, in microseconds per robot: the
    same observation two ways, the first as `World.step` computes it."""
    state = world._sensed_objects()
    own = _seconds_per_call(lambda: world.graphs.sense(*state), repeats, world.device)
    eager = _seconds_per_call(lambda: sensing.sense(world.laser, *state), repeats, world.device, calls=2)
    return own * 1e6 / world.num_worlds, eager * 1e6 / world.num_worlds


def measure(scenario: str, batch: int, device: str, repeats: int, compile: bool = True) -> dict[str, float]:
    """One row: env-steps/s of the simulator and its reading's cost per robot both ways."""
    world = World(make_scenario(scenario), batch, device=device, seed=0, compile=compile)
    row = {"sim": measure_sim(world, steps_for(batch), repeats)}
    row["reading_us"], row["eager_reading_us"] = measure_reading(world, repeats)
    return row


def measure_pool(
    pool: int, batch: int, device: str, repeats: int, compile: bool = True, steps: int | None = None
) -> dict[str, float]:
    """`dynamic` in a pool of `pool` procedural plans (`layout_pool`) against `dynamic` in the office and in the
    pool's first plan alone (every world in it: the cost of the plans' walls without the mix): env-steps/s of each
    (medians of `repeats` timings taken in turns, after all are warm) and the plans' most segments."""
    scenarios = {
        "office": make_scenario("dynamic"),
        "one_plan": make_scenario("dynamic", layout="procedural"),
        "pool": make_scenario("dynamic", layout="procedural", layout_pool=pool),
    }
    worlds = {key: World(c, batch, device=device, seed=0, compile=compile) for key, c in scenarios.items()}
    steps = steps or steps_for(batch)
    actions = torch.randint(0, 4, (steps, batch), device=worlds["office"].device)
    for world in worlds.values():
        time_world(world, actions[:5])
    times: dict[str, list[float]] = {key: [] for key in worlds}
    for _ in range(repeats):
        for key, world in worlds.items():
            times[key].append(time_world(world, actions))
    row = {key: batch * steps / statistics.median(seconds) for key, seconds in times.items()}
    return {**row, "segments": worlds["pool"].laser.segments.shape[-2]}


POOL_TABLE = [
    "",
    "A batch of different layouts (`layout_pool`): `dynamic` with each world in its own procedural plan, drawn",
    "per episode, against `dynamic` in the office and in the pool's first plan alone (the plans' walls without",
    "the mix); timed in turns in one process (medians):",
    "",
    "| plans | most segments | B | office env-steps/s | one plan env-steps/s | pool env-steps/s | office / pool "
    "| one plan / pool |",
    "|---:|---:|---:|---:|---:|---:|---:|---:|",
]


def pool_line(pool: int, batch: int, row: dict[str, float]) -> str:
    """A row of `POOL_TABLE` from `measure_pool`'s figures."""
    office, one, pooled = row["office"], row["one_plan"], row["pool"]
    rates = f"{office:,.0f} | {one:,.0f} | {pooled:,.0f} | {office / pooled:.2f} | {one / pooled:.2f}"
    return f"| {pool} | {row['segments']} | {batch} | {rates} |"


HEADER = "| preset | B | sim env-steps/s |\n|---|---:|---:|"
READING_TABLE = [
    "",
    "The laser's reading alone, microseconds per robot: the worlds' own path (on the CPU the C kernel of",
    "`qnav.sim.native`) and the eager torch reading that tests/test_raycast.py holds to a float64 reference:",
    "",
    "| preset | B | reading us/robot | eager torch us/robot | eager / reading |",
    "|---|---:|---:|---:|---:|",
]


def reading_line(scenario: str, batch: int, row: dict[str, float]) -> str:
    """A row of `READING_TABLE` from `measure`'s figures."""
    own, eager = row["reading_us"], row["eager_reading_us"]
    return f"| {scenario} | {batch} | {own:.3f} | {eager:.3f} | {eager / own:.1f} |"


def main(argv: list[str] | None = None) -> None:
    """Print the table for the presets and batch sizes asked for."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="*", default=["dynamic", "stationary", "waterworld"], help="none: skip")
    parser.add_argument("--batch-sizes", nargs="+", type=int, default=[1024])
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--eager", action="store_true", help="no torch.compile (and no C kernel)")
    parser.add_argument("--pool", type=int, default=0, help="also P procedural plans, one per world, against dynamic")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    name = torch.cuda.get_device_name() if args.device.startswith("cuda") else "cpu"
    print(f"torch {torch.__version__}, device {args.device} ({name}), {args.threads} thread(s), "
          f"compile={not args.eager}; medians of {args.repeats}\n")  # fmt: skip
    if args.scenarios:
        print(HEADER, flush=True)
        readings = []
        for scenario in args.scenarios:
            for batch in args.batch_sizes:
                row = measure(scenario, batch, args.device, args.repeats, not args.eager)
                print(f"| {scenario} | {batch} | {row['sim']:,.0f} |", flush=True)
                readings.append(reading_line(scenario, batch, row))
        print("\n".join([*READING_TABLE, *readings]), flush=True)
    if args.pool:
        print("\n".join(POOL_TABLE), flush=True)
        for batch in args.batch_sizes:
            row = measure_pool(args.pool, batch, args.device, args.repeats, not args.eager)
            print(pool_line(args.pool, batch, row), flush=True)


if __name__ == "__main__":
    main()

"""`qnav bench-train`: the learner against its bound, in one run. The bound is the bare update in plain torch (no
replay, no TorchRL: online forward on s and s', target forward on s', smooth L1, backward, clipping, Adam; eager
and compiled); beside it the real pipeline of `qnav train` with its config (collector process, n-step
transitions, replay, the update, target updates, the weights sent back), with where its time goes. The
pipeline runs its update two ways: `Learner` (what `qnav train` runs) and TorchRL's `DQNLoss` with
`replay.sample()` per update (what it ran before), so the breakdown shows what each part costs."""

from __future__ import annotations

import copy
import statistics
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import replace
from datetime import datetime

import torch
import torch.nn.functional as F

from qnav.agents.dqn import make_collector, make_transitions, write_priorities
from qnav.agents.networks import QNetwork
from qnav.cli.app import hydra_app, run_dir
from qnav.cli.schema import TrainConfig
from qnav.cpu import mkl_shim_loaded
from qnav.training.loop import batch_row, build

BATCHES, REPEATS, WARMUP = 20, 5, 3  # collector batches per measured stretch, stretches per path, batches before
BARE_UPDATES = 60  # bare updates per repeat


class Stopwatch:
    """Seconds per named section, summed over a stretch."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)

    def time(self, section: str, fn: Callable, *args):
        start = time.perf_counter()
        out = fn(*args)
        self.seconds[section] += time.perf_counter() - start
        return out


def bare_update(cfg: TrainConfig, compiled: bool) -> Callable[[], int]:
    """The recipe's update in plain torch on fixed random minibatches; each call makes `BARE_UPDATES` updates and
    returns the samples they used. Compiled: the loss (with its backward) and the clipped Adam step as
    `torch.compile` graphs, what `torch.compile` makes of a plain training step."""
    algo, obs_dim = cfg.algo, 152
    net = QNetwork(cfg.network, obs_dim)
    target = copy.deepcopy(net).requires_grad_(False)
    optimizer = torch.optim.Adam(net.parameters(), lr=algo.lr)
    params, size, gamma = list(net.parameters()), algo.batch_size, torch.tensor(algo.gamma)
    data = [
        (
            torch.randn(size, obs_dim),
            torch.randint(0, 4, (size,)),
            torch.randn(size, obs_dim),
            torch.randn(size, 1),
            torch.rand(size, 1) < 0.05,
            torch.randint(1, algo.n_step + 1, (size, 1)),
        )
        for _ in range(8)
    ]

    def loss_of(obs, action, next_obs, reward, terminated, steps):
        q = net(obs).gather(-1, action.unsqueeze(-1)).squeeze(-1)
        with torch.no_grad():
            picked = net(next_obs).argmax(-1, keepdim=True)
            y = (reward + gamma**steps * (~terminated).int() * target(next_obs).gather(-1, picked)).squeeze(-1)
        return F.smooth_l1_loss(q, y)

    def step():
        torch.nn.utils.clip_grad_norm_(params, algo.grad_clip or float("inf"))
        optimizer.step()

    loss_fn, step_fn = (torch.compile(loss_of), torch.compile(step)) if compiled else (loss_of, step)

    def run() -> int:
        for i in range(BARE_UPDATES):
            loss = loss_fn(*data[i % len(data)])
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            step_fn()
        return BARE_UPDATES * size

    run()  # compiles
    return run


class Pipeline:
    """The training pipeline of `qnav train` (its own parts, `qnav.training.loop.build`), measured in stretches of
    `BATCHES` collector batches, its update either `Learner` or the TorchRL path it replaced."""

    def __init__(self, cfg: TrainConfig, stretches: int) -> None:
        compiled = cfg.algo.compile_update is not False  # measured as a long run of `qnav train` runs, compiled
        self.cfg = cfg
        parts = build(replace(cfg, algo=replace(cfg.algo, compile_update=compiled)))  # `qnav train`'s own parts
        self.parts, self.egreedy, self.replay, self.learner = parts, parts.exploration, parts.replay, parts.learner
        self.loss, self.updater, self.optimizer = parts.loss_module, parts.target_updater, parts.optimizer
        frames = cfg.collector.frames_per_batch * (WARMUP + 1 + stretches * BATCHES)
        self.collector = make_collector(parts.env, parts.behaviour, cfg.collector, frames, cfg.seed, parts.guide)
        self.batches = iter(self.collector)
        self.transitions = make_transitions(cfg.algo)
        self.stretch(WARMUP, "learner")  # the worlds' and the update's graphs compile, the memory fills
        self.stretch(1, "torchrl")

    def _torchrl_update(self, watch: Stopwatch) -> None:
        """`qnav.agents.dqn.update` cut into its parts: sample, DQNLoss, backward, clipping and Adam, target."""
        algo = self.cfg.algo
        sample = watch.time("replay.sample()", self.replay.sample)
        loss = watch.time("DQNLoss forward", lambda: self.loss(sample)["loss"])

        def backward():
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()

        watch.time("backward", backward)

        def clip_and_step():
            if algo.grad_clip is not None:
                torch.nn.utils.clip_grad_norm_(self.optimizer.param_groups[0]["params"], algo.grad_clip)
            self.optimizer.step()

        watch.time("clipping + Adam", clip_and_step)
        watch.time("target update", self.updater.step)
        watch.time("priorities", write_priorities, self.replay, sample)

    def _learner_update(self, watch: Stopwatch) -> None:
        draws = self.learner.minibatches()
        while (minibatch := watch.time("minibatches (one draw, one read)", next, draws, None)) is not None:
            watch.time("Learner.step", self.learner.step, minibatch)

    def stretch(self, batches: int, path: str) -> tuple[float, dict[str, float]]:
        """(frames/s, seconds per section) over `batches` collector batches with the `path` update."""
        watch, frames = Stopwatch(), 0
        update = self._learner_update if path == "learner" else self._torchrl_update
        start = time.perf_counter()
        for _ in range(batches):
            batch = watch.time("waiting for the collector", next, self.batches)
            frames += batch.numel()
            watch.time("epsilon", self.egreedy.step, batch.numel())
            stored = watch.time("n-step transitions", self.transitions, batch)
            watch.time("replay.extend", self.replay.extend, stored)
            if path == "learner":
                update(watch)
            else:
                for _ in range(self.cfg.algo.updates_per_batch):
                    update(watch)
            if self.cfg.collector.workers:
                watch.time("weights to the collector", self.collector.update_policy_weights_)
            watch.time("the loop's log row", batch_row, batch, self.parts, [], 0.0)
        elapsed = time.perf_counter() - start
        watch.seconds["other"] = elapsed - sum(watch.seconds.values())
        return frames / elapsed, dict(watch.seconds)

    def shutdown(self) -> None:
        self.collector.shutdown()


def learner_alone(pipeline: Pipeline) -> Callable[[], int]:
    """`Learner.step` on minibatches already read from the pipeline's memory: the update without its inputs."""
    batches = list(pipeline.learner.minibatches())

    def run() -> int:
        for i in range(BARE_UPDATES):
            pipeline.learner.step(batches[i % len(batches)])
        return BARE_UPDATES * pipeline.cfg.algo.batch_size

    return run


def rate(run: Callable[[], int]) -> float:
    start = time.perf_counter()
    samples = run()
    return samples / (time.perf_counter() - start)


@hydra_app("train")
def main(cfg: TrainConfig) -> None:
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    algo, fpb = cfg.algo, cfg.collector.frames_per_batch
    samples_per_frame = algo.updates_per_batch * algo.batch_size / fpb
    started = datetime.now()
    pipeline = Pipeline(cfg, 2 * REPEATS)
    bare = {"eager": bare_update(cfg, compiled=False), "compiled": bare_update(cfg, compiled=True)}
    alone = learner_alone(pipeline)
    rates: dict[str, list[float]] = defaultdict(list)
    sections: dict[str, list[dict[str, float]]] = defaultdict(list)
    for _ in range(REPEATS):  # interleaved, so that a change in the host's speed reaches every figure alike
        for path in ("learner", "torchrl"):
            fps, seconds = pipeline.stretch(BATCHES, path)
            rates[path].append(fps)
            sections[path].append(seconds)
        for name, run in bare.items():
            rates[f"bare {name}"].append(rate(run) / samples_per_frame)
        rates["learner alone"].append(rate(alone) / samples_per_frame)
    pipeline.shutdown()
    median = {name: statistics.median(values) for name, values in rates.items()}
    bound = median["bare compiled"]

    workers = cfg.collector.workers
    where = f"{workers} collector process(es) beside the learner" if workers else "collection and updates in turn"
    mkl = "MKL with qnav's shim (AVX-512 kernels on AMD, qnav/cpu.py)" if mkl_shim_loaded() else "MKL's own kernels"
    lines = [
        f"Measured {started:%Y-%m-%d %H:%M}, {cfg.threads} torch thread(s) per process, scenario {cfg.scenario.name}, "
        f"{cfg.collector.num_envs} envs, {fpb} frames and {algo.updates_per_batch} updates of {algo.batch_size} per "
        f"batch ({samples_per_frame:g} samples a frame), network {cfg.network.name}, n_step {algo.n_step}, "
        f"double_dqn {algo.double_dqn}, {where}, {mkl}. Medians of {REPEATS}, interleaved: pipelines over {BATCHES} "
        f"batches, bare updates over {BARE_UPDATES} updates. Frames/s of an update alone: its samples/s / "
        f"{samples_per_frame:g}.",
        "",
        "| what | frames/s | samples/s | / compiled bare bound |",
        "|---|---:|---:|---:|",
    ]
    names = {
        "bare eager": "bare update, plain torch, eager (Adam, clipping; no replay, no TorchRL)",
        "bare compiled": "bare update, plain torch, compiled: **the bound**",
        "learner alone": f"`Learner.step` alone (compiled: {algo.compile_update is not False}), minibatches ready",
        "learner": "**pipeline, `Learner`** (what `qnav train` runs)",
        "torchrl": "pipeline, TorchRL `DQNLoss` + `replay.sample()` per update (before)",
    }
    for key, label in names.items():
        fps = median[key]
        lines.append(f"| {label} | {fps:,.0f} | {fps * samples_per_frame:,.0f} | {fps / bound:.2f} |")
    lines += ["", "Where each pipeline's time goes (ms per collector batch, medians):", ""]
    lines += ["| section | `Learner` | TorchRL |", "|---|---:|---:|"]
    keys = list(dict.fromkeys(k for path in ("learner", "torchrl") for s in sections[path] for k in s))
    for key in keys:
        cells = []
        for path in ("learner", "torchrl"):
            values = [s.get(key, 0.0) for s in sections[path]]
            cells.append(f"{1000 * statistics.median(values) / BATCHES:.2f}" if any(values) else "")
        lines.append(f"| {key} | {cells[0]} | {cells[1]} |")
    totals = [1000 * fpb / median[path] for path in ("learner", "torchrl")]
    lines.append(f"| **per batch, all** | **{totals[0]:.1f}** | **{totals[1]:.1f}** |")
    print("\n".join(lines))
    (run_dir() / "BENCHMARKS.train.md").write_text("\n".join(lines) + "\n")

"""`qnav bench-train`: end-to-end training throughput (frames/s, updates included) of the TorchRL pipeline
against a minimal pure-torch DQN loop on the same simulator, network and settings, in the same process."""

from __future__ import annotations

import copy
import statistics
import time
from datetime import date

import torch
import torch.nn.functional as F

from qnav.agents.dqn import (
    make_actor,
    make_collector,
    make_env,
    make_exploration,
    make_loss,
    make_optimizer,
    make_replay,
    make_transitions,
    update,
    write_priorities,
)
from qnav.agents.networks import QNetwork
from qnav.cli.app import hydra_app, run_dir
from qnav.cli.schema import TrainConfig
from qnav.sim import World


def torchrl_pipeline(cfg: TrainConfig, batches: int) -> tuple[float, float]:
    """(frames/s, updates/s) of the training loop of `qnav train` (collector, replay, DQNLoss, updater) after
    warm-up, with `collector.workers` collector processes (0: collection and updates take turns)."""
    algo, workers = cfg.algo, cfg.collector.workers
    compile_sim = cfg.collector.compile_sim and not workers  # with collector processes this env gives the specs
    env = make_env(cfg.scenario, cfg.collector.num_envs, seed=cfg.seed, compile_sim=compile_sim)  # on the CPU
    actor = make_actor(env, cfg.network)
    policy, egreedy = make_exploration(actor, env, cfg.epsilon)
    loss, updater = make_loss(actor, algo)
    optimizer = make_optimizer(loss, algo)
    replay = make_replay(algo)
    fpb = cfg.collector.frames_per_batch
    collector = make_collector(env, policy, cfg.collector, fpb * (batches + 3), cfg.seed)
    transitions = make_transitions(algo)
    start, updates = None, 0
    for i, batch in enumerate(collector):
        if i == 3:  # after compilation and the first replay fill
            start, updates = time.perf_counter(), 0
        egreedy.step(batch.numel())
        replay.extend(transitions(batch))
        for _ in range(algo.updates_per_batch):
            sample = replay.sample()
            update(loss, optimizer, updater, sample, algo.grad_clip)
            write_priorities(replay, sample)
            updates += 1
        if workers:
            collector.update_policy_weights_()
    elapsed = time.perf_counter() - start
    collector.shutdown()
    return fpb * batches / elapsed, updates / elapsed


def pure_loop(cfg: TrainConfig, batches: int) -> float:
    """The same algorithm written as plain tensors: no TensorDict, no collector, no loss module."""
    algo, B = cfg.algo, cfg.collector.num_envs
    world = World(cfg.scenario, B, seed=cfg.seed, compile=cfg.collector.compile_sim)
    net = QNetwork(cfg.network, world.obs_dim)
    target = copy.deepcopy(net).requires_grad_(False)
    optimizer = torch.optim.Adam(net.parameters(), lr=algo.lr)
    cap, D = algo.replay_capacity, world.obs_dim
    buf_obs, buf_next = torch.zeros(cap, D), torch.zeros(cap, D)
    buf_act, buf_rew, buf_term = (
        torch.zeros(cap, dtype=torch.long),
        torch.zeros(cap),
        torch.zeros(cap, dtype=torch.bool),
    )
    size = pointer = updates = 0
    steps_per_batch = cfg.collector.frames_per_batch // B
    obs, start = world.obs, None
    for i in range(batches + 3):
        if i == 3:
            start = time.perf_counter()
        for _ in range(steps_per_batch):
            with torch.no_grad():
                action = net(obs).argmax(-1)
            explore = torch.rand(B) < cfg.epsilon.value(0)
            action = torch.where(explore, torch.randint(0, 4, (B,)), action)
            out = world.step(action)
            idx = (pointer + torch.arange(B)) % cap
            buf_obs[idx], buf_next[idx], buf_act[idx] = obs, out.obs, action
            buf_rew[idx], buf_term[idx] = out.reward, out.terminated
            pointer, size = (pointer + B) % cap, min(size + B, cap)
            done = out.terminated | out.truncated
            obs = world.reset(done) if bool(done.any()) else out.obs
        for _ in range(algo.updates_per_batch):
            j = torch.randint(0, size, (algo.batch_size,))
            q = net(buf_obs[j]).gather(-1, buf_act[j, None]).squeeze(-1)
            with torch.no_grad():
                next_q = target(buf_next[j]).gather(-1, net(buf_next[j]).argmax(-1, keepdim=True)).squeeze(-1)
                y = buf_rew[j] + algo.gamma * (~buf_term[j]) * next_q
            loss = F.smooth_l1_loss(q, y)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), algo.grad_clip or float("inf"))
            optimizer.step()
            updates += 1
            if updates % algo.hard_every == 0:
                target.load_state_dict(net.state_dict())
    return cfg.collector.frames_per_batch * batches / (time.perf_counter() - start)


@hydra_app("train")
def main(cfg: TrainConfig) -> None:
    torch.set_num_threads(cfg.threads)
    batches, repeats = 30, 3
    torchrl_runs = [torchrl_pipeline(cfg, batches) for _ in range(repeats)]
    pure_rates = [pure_loop(cfg, batches) for _ in range(repeats)]
    rl = statistics.median(rate for rate, _ in torchrl_runs)
    rl_updates = statistics.median(u for _, u in torchrl_runs)
    pure = statistics.median(pure_rates)
    workers, per_frame = cfg.collector.workers, cfg.algo.updates_per_batch / cfg.collector.frames_per_batch
    where = f"{workers} collector process(es) beside the learner" if workers else "collection and updates in turn"
    lines = [
        f"Measured {date.today()}, {cfg.threads} thread(s) per process, scenario {cfg.scenario.name}, "
        f"{cfg.collector.num_envs} envs, "
        f"{cfg.collector.frames_per_batch} frames and {cfg.algo.updates_per_batch} updates of {cfg.algo.batch_size} "
        f"per batch, network {cfg.network.name}; medians of {repeats} x {batches} batches.",
        "",
        "| pipeline | frames/s (updates included) | updates/s |",
        "|---|---:|---:|",
        f"| TorchRL (Collector, replay, DQNLoss, HardUpdate; {where}) | {rl:,.0f} | {rl_updates:,.0f} |",
        f"| pure torch loop (one process) | {pure:,.0f} | {pure * per_frame:,.0f} |",
        f"| TorchRL / pure | {rl / pure:.2f} | |",
    ]
    print("\n".join(lines))
    (run_dir() / "BENCHMARKS.train.md").write_text("\n".join(lines) + "\n")

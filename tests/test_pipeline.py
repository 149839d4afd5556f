"""The pipelined collector: workers beside the learner, yet every batch a function of the seed, and resumable."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from qnav.agents.config import EpsilonConfig, NetworkConfig
from qnav.agents.dqn import env_factories, make_actor, make_env, make_exploration
from qnav.agents.pipeline import PipelinedCollector
from qnav.sim import make_scenario

FPB, WORLDS = 256, 8


def learner():
    """A policy and a stand-in for its updates: weights and epsilon move after every batch, as in training."""
    torch.manual_seed(0)
    env = make_env(make_scenario("dynamic"), WORLDS, seed=0)
    actor = make_actor(env, NetworkConfig())
    policy, egreedy = make_exploration(actor, env, EpsilonConfig())

    def update(k: int) -> None:
        with torch.no_grad():
            for p in actor.parameters():
                p.mul_(0.99).add_(0.001 * (k + 1))
        egreedy.step(FPB)

    return policy, update


def collect(batches: int, workers: int = 1, stop_after: int | None = None, state=None, start: int = 0):
    """Fingerprints of the batches (and the collector's state after batch `stop_after`)."""
    policy, update = learner()
    for k in range(start):  # the learner as it was when the state was taken
        update(k)
    factories = env_factories(workers, make_scenario("dynamic"), WORLDS, seed=0, threads=1)
    collector = PipelinedCollector(factories, policy, FPB, FPB * batches, seed=0, state=state)
    prints, saved = [], None
    try:
        for k, batch in enumerate(collector, start=start):
            assert batch.numel() == FPB
            prints.append((batch["next", "observation"].sum().item(), batch["action"].sum().item()))
            update(k)
            collector.update_policy_weights_()
            if k == stop_after:
                saved = collector.state_dict()
                break
    finally:
        collector.shutdown()
    return prints, saved


@pytest.mark.heavy
@pytest.mark.parametrize("workers", [1, pytest.param(2, marks=pytest.mark.slow)])
def test_batches_depend_on_the_seed_alone_and_a_restored_collector_carries_on(workers):
    whole, _ = collect(6, workers)
    assert collect(6, workers)[0] == whole  # whichever side is faster
    head, state = collect(6, workers, stop_after=2)
    tail, _ = collect(3, workers, state=state, start=3)
    assert head + tail == whole


@pytest.mark.subprocess  # a learner process of its own, to be killed
def test_a_killed_learner_leaves_no_collector_process():
    """SIGKILL gives the learner no chance to stop its workers: they end when their pipe closes."""
    probe = (
        "import sys, torch; sys.path.insert(0, 'tests'); from test_pipeline import learner; "
        "from qnav.agents.dqn import env_factories; from qnav.agents.pipeline import PipelinedCollector; "
        "from qnav.sim import make_scenario\n"
        "if __name__ == '__main__':\n"
        "    policy, update = learner()\n"
        "    factories = env_factories(2, make_scenario('dynamic'), 8, seed=0, threads=1)\n"
        "    c = PipelinedCollector(factories, policy, 256, 10**9)\n"
        "    for k, b in enumerate(c):\n"
        "        update(k); c.update_policy_weights_()\n"
        "        if k == 0: print(*(p.pid for p in c.processes), flush=True)\n"
    )  # the pids once the workers collect: a start-up on a loaded machine takes longer than the wait below
    learner_process = subprocess.Popen([sys.executable, "-c", probe], stdout=subprocess.PIPE, text=True)
    pids = [int(p) for p in learner_process.stdout.readline().split()]
    assert len(pids) == 2
    time.sleep(1)  # collecting the next batch
    os.kill(learner_process.pid, signal.SIGKILL)
    learner_process.wait()
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and any(alive(pid) for pid in pids):
        time.sleep(0.2)
    assert not any(alive(pid) for pid in pids)


def alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"

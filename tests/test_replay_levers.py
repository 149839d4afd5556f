"""The optional DQN levers: prioritised replay (its sampler, with DQNLoss's TD errors and importance weights), the
lr schedule and the moving average of the weights; all off by default. Their resume-exactness: tests/test_train.py."""

import math

import pytest
import torch
from tensordict import TensorDict

from qnav.agents.config import DQNConfig, NetworkConfig
from qnav.agents.dqn import (
    Learner,
    load_replay_state,
    make_actor,
    make_env,
    make_loss,
    make_lr_schedule,
    make_optimizer,
    make_replay,
    make_transitions,
    make_weight_average,
    planned_updates,
    replay_state,
    update,
    write_priorities,
)
from qnav.agents.replay import PrioritySampler
from qnav.sim import make_scenario

N, HOT = 64, torch.tensor([3, 17, 42])  # transitions in memory; the few whose reward the network is far from


@pytest.fixture(scope="module")
def actor():
    torch.manual_seed(0)
    return make_actor(make_env(make_scenario("dynamic"), 1, seed=0), NetworkConfig(hidden=[8]))


def transitions(obs_dim: int) -> TensorDict:
    """Terminal one-step transitions (the target is the reward): 0 for most, 50 for `HOT`."""
    reward = torch.zeros(N, 1)
    reward[HOT] = 50.0
    done = torch.ones(N, 1, dtype=torch.bool)
    observation = torch.rand(N, obs_dim)
    nxt = {"observation": observation, "reward": reward, "done": done, "terminated": done}
    return TensorDict({"observation": observation, "action": torch.zeros(N, dtype=torch.long), "next": nxt}, [N])


def test_the_default_memory_is_uniform_and_the_levers_are_off():
    algo = DQNConfig()
    assert not algo.prioritized and algo.lr_schedule == "constant"
    assert not isinstance(make_replay(algo).sampler, PrioritySampler)
    assert make_lr_schedule(make_optimizer(torch.nn.Linear(2, 2), algo), algo, 100) is None


def test_updates_raise_the_priorities_of_large_td_errors_and_those_are_sampled_more(actor):
    torch.manual_seed(0)
    algo = DQNConfig(prioritized=True, replay_capacity=N, batch_size=N, n_step=1, lr=1e-6, double_dqn=False)
    replay = make_replay(algo)
    replay.extend(transitions(actor.module[0].module.obs_dim))
    loss, updater = make_loss(actor, algo)
    sampler = replay.sampler
    fresh = torch.tensor(1 + algo.priority_eps).pow(algo.priority_alpha)  # the default (largest) raw priority: 1
    assert torch.equal(sampler.priorities[:N], fresh.expand(N))  # what a new transition gets

    sample = replay.sample()
    assert torch.equal(sample["priority_weight"], torch.ones(N))  # equal priorities, no correction yet
    update(loss, make_optimizer(loss, algo), updater, sample, None)
    write_priorities(replay, sample)
    td = sample["td_error"].sqrt().squeeze(-1)  # DQNLoss writes the squared TD error
    hot = torch.isin(torch.arange(N), HOT)
    assert td[torch.isin(sample["index"], HOT)].min() > 40 > 1 > td[~torch.isin(sample["index"], HOT)].max()
    seen = torch.zeros(N, dtype=torch.bool)
    seen[sample["index"]] = True
    expected = (td + algo.priority_eps).pow(algo.priority_alpha)
    assert torch.allclose(sampler.priorities[sample["index"]], expected)
    assert torch.equal(sampler.priorities[~seen], fresh.expand((~seen).sum()))  # not sampled: unchanged
    assert sampler.max_priority > 40  # what the next new transition gets

    draws = torch.cat([replay.sample()["index"] for _ in range(50)])
    share = torch.isin(draws, HOT).float().mean()
    p = sampler.priorities[:N]
    assert share > 0.3 > hot.float().mean()  # 3 of 64 transitions, about half the draws
    assert abs(share - p[hot].sum() / p.sum()) < 0.05  # P(i) = p_i / sum p

    # the importance weights (p_i / min p) ^ -beta reach DQNLoss: its loss is the weighted mean
    sample = replay.sample()
    weights = sample["priority_weight"]
    assert torch.allclose(weights, (p[sample["index"]] / p.min()).pow(-algo.priority_beta))
    assert weights.max() <= 1 and weights[torch.isin(sample["index"], HOT)].max() < 0.5  # the frequent: down
    weighted = loss(sample)["loss"]
    plain = loss(sample.exclude("priority_weight", "td_error"))["loss"]
    squared = sample["td_error"].squeeze(-1)  # the per-transition smooth_l1: quadratic below |delta| = 1
    smooth = torch.where(squared < 1, 0.5 * squared, squared.sqrt() - 0.5)
    assert torch.allclose(weighted, (smooth * weights).sum() / weights.sum())
    assert not torch.allclose(weighted, plain)


def test_the_priorities_are_saved_and_restored_with_the_memory(actor):
    algo = DQNConfig(prioritized=True, replay_capacity=2 * N, batch_size=16)
    replay = make_replay(algo)
    replay.extend(transitions(actor.module[0].module.obs_dim))
    replay.update_priority(torch.arange(8), torch.arange(8.0) * 10)
    state = replay_state(replay)
    again = make_replay(algo)
    load_replay_state(again, state)
    assert torch.equal(again.sampler.priorities, replay.sampler.priorities)
    assert again.sampler.max_priority == replay.sampler.max_priority == 70
    torch.manual_seed(1)
    first = replay.sample()
    torch.manual_seed(1)
    assert (again.sample() == first).all()


def test_beta_anneals_over_the_run():
    algo = DQNConfig(prioritized=True, total_frames=1000, priority_beta=0.4)
    assert [algo.beta(f) for f in (0, 500, 1000, 2000)] == pytest.approx([0.4, 0.7, 1.0, 1.0])
    assert DQNConfig(priority_beta_end=0.4).beta(500) == 0.4  # beta_end = beta: constant


@pytest.mark.parametrize("schedule", ["linear", "cosine"])
def test_the_lr_follows_its_schedule_over_the_runs_updates(schedule):
    algo = DQNConfig(lr=1e-3, lr_schedule=schedule, lr_end=0.1)
    optimizer = make_optimizer(torch.nn.Linear(2, 2), algo)
    lr_schedule = make_lr_schedule(optimizer, algo, 10)
    seen = []
    for _ in range(12):
        seen.append(optimizer.param_groups[0]["lr"])
        optimizer.step()
        lr_schedule.step()
    if schedule == "linear":
        expected = [1e-3 * (1 - 0.9 * min(k, 10) / 10) for k in range(12)]
    else:
        expected = [1e-3 * (0.1 + 0.45 * (1 + math.cos(math.pi * min(k, 10) / 10))) for k in range(12)]
    assert seen == pytest.approx(expected, rel=1e-12)
    assert seen[0] == 1e-3 and seen[10] == seen[11] == pytest.approx(1e-4)  # held at the end


def test_the_schedule_spans_the_updates_the_loop_makes():
    algo = DQNConfig(total_frames=3072, warmup_frames=512, updates_per_batch=2)  # conf/debug/tiny.yaml's
    assert planned_updates(algo, 256) == 11 * 2  # batches 2..12 end at or past warm-up
    assert planned_updates(DQNConfig(total_frames=3000, warmup_frames=0, updates_per_batch=3), 256) == 12 * 3
    assert planned_updates(DQNConfig(total_frames=512, warmup_frames=10_000), 256) == 0


def test_the_brain_is_a_moving_average_of_the_online_weights_when_asked():
    assert make_weight_average(torch.nn.Linear(2, 2), DQNConfig()) is None  # the default: the last weights
    network = torch.nn.Linear(2, 2)
    average = make_weight_average(network, DQNConfig(ema_decay=0.9))
    expected = None
    for _ in range(5):
        with torch.no_grad():
            network.weight.mul_(-2.0).add_(1.0)
        average.update_parameters(network)
        expected = network.weight.clone() if expected is None else 0.9 * expected + 0.1 * network.weight
    assert torch.allclose(average.module.weight, expected)
    assert not torch.allclose(average.module.weight, network.weight)


def learning_setup(algo: DQNConfig, n: int = 2048):
    """A network, DQNLoss, optimizer, target updater, lr schedule, average and a replay memory of random n-step
    transitions shaped as `make_transitions` stores them, all from seed 0 (so two calls build the same)."""
    torch.manual_seed(0)
    actor = make_actor(make_env(make_scenario("dynamic"), 1, seed=0), NetworkConfig(hidden=[32, 32], head="dueling"))
    network = actor.module[0].module
    loss, updater = make_loss(actor, algo)
    optimizer = make_optimizer(loss, algo)
    replay = make_replay(algo)
    terminated = torch.rand(n, 1) < 0.1
    nxt = {"observation": torch.randn(n, network.obs_dim), "reward": torch.randn(n, 1), "done": terminated}
    data = {"observation": torch.randn(n, network.obs_dim), "action": torch.randint(0, 4, (n,))}
    data |= {"next": nxt | {"terminated": terminated}, "steps_to_next_obs": torch.randint(1, 4, (n,))}
    replay.extend(TensorDict(data, [n]))
    lr_schedule, average = make_lr_schedule(optimizer, algo, 40), make_weight_average(network, algo)
    return network, loss, optimizer, updater, lr_schedule, average, replay


RECIPES = {
    "defaults": {},  # double DQN, smooth L1, n-step discounts, Adam, clipping, hard target copies
    "levers": {"prioritized": True, "lr_schedule": "cosine", "ema_decay": 0.9, "target_update": "soft"},
    "paper": {"optimizer": "sgd", "lr": 0.005, "loss": "l2", "double_dqn": False, "grad_clip": None},
}


@pytest.mark.parametrize("recipe", RECIPES)
def test_the_learner_makes_the_updates_of_dqnloss_and_the_optimizer(recipe):
    """`Learner.minibatches` + `Learner.step` (what the loop runs) against `replay.sample()` + `update` (DQNLoss,
    backward, clipping, torch.optim's step): the same transitions drawn, the same losses, weights and optimizer
    state to float32 rounding."""
    algo = DQNConfig(batch_size=64, updates_per_batch=4, hard_every=3, **RECIPES[recipe])
    network, loss, optimizer, updater, lr_schedule, average, replay = learning_setup(algo)
    torch.manual_seed(1)
    reference, drawn = [], []
    for _ in range(3 * algo.updates_per_batch):
        sample = replay.sample()
        drawn.append(sample["index"])
        reference.append(update(loss, optimizer, updater, sample, algo.grad_clip, lr_schedule))
        write_priorities(replay, sample)
        if average is not None:
            average.update_parameters(network)
    expected = (network.state_dict(), optimizer.state_dict()["state"], replay.sampler)

    network, loss, optimizer, updater, lr_schedule, average, replay = learning_setup(algo)
    learner = Learner(network, loss, optimizer, updater, replay, algo, lr_schedule, average, compile=False)
    torch.manual_seed(1)
    losses, indices = [], []
    for _ in range(3):
        for minibatch in learner.minibatches():
            indices.append(minibatch.index)
            losses.append(learner.step(minibatch))
    assert all(torch.equal(a, b) for a, b in zip(indices, drawn, strict=True))
    assert torch.allclose(torch.stack(losses), torch.stack(reference), rtol=1e-5, atol=1e-7)
    weights, state, sampler = expected
    for name, value in network.state_dict().items():
        assert torch.allclose(value, weights[name], rtol=1e-5, atol=1e-6), name
    assert optimizer.state_dict()["state"].keys() == state.keys()
    for key, moments in optimizer.state_dict()["state"].items():
        for name, value in moments.items():
            assert torch.allclose(value, state[key][name], rtol=1e-4, atol=1e-9), name
    if algo.prioritized:
        assert torch.allclose(replay.sampler.priorities, sampler.priorities, rtol=1e-4)
    if average is not None:
        assert not torch.allclose(average.module.head.weight, network.head.weight)


@pytest.mark.slow  # compiles the update: about a minute here
def test_the_compiled_learner_matches_the_eager_one_and_resumes_bit_for_bit():
    """The compiled graph computes the eager update to float32 rounding; and a learner rebuilt from the state
    dicts (as a resumed run is) continues exactly as the uninterrupted one."""
    algo = DQNConfig(batch_size=64, updates_per_batch=4, hard_every=3)

    def run(compile: bool, batches: int, state=None):
        network, loss, optimizer, updater, lr_schedule, average, replay = learning_setup(algo)
        if state is not None:
            loss.load_state_dict(state["loss"])
            optimizer.load_state_dict(state["optimizer"])
            updater.counter = state["counter"]
            torch.set_rng_state(state["rng"])
        else:
            torch.manual_seed(1)
        learner = Learner(network, loss, optimizer, updater, replay, algo, lr_schedule, average, compile=compile)
        losses = [learner.step(minibatch) for _ in range(batches) for minibatch in learner.minibatches()]
        saved = {"loss": loss.state_dict(), "optimizer": optimizer.state_dict(), "counter": updater.counter}
        return torch.stack(losses), network.state_dict(), saved | {"rng": torch.get_rng_state()}

    eager, eager_weights, _ = run(False, 4)
    whole, whole_weights, _ = run(True, 4)
    assert torch.allclose(whole, eager, rtol=1e-5) and not torch.equal(whole, eager[:0])
    for name, value in whole_weights.items():
        assert torch.allclose(value, eager_weights[name], rtol=1e-5, atol=1e-6), name
    head, _, state = run(True, 2)
    tail, weights, _ = run(True, 2, state)
    assert torch.equal(torch.cat([head, tail]), whole)
    assert all(torch.equal(value, whole_weights[name]) for name, value in weights.items())


@pytest.mark.heavy
@pytest.mark.parametrize("recipe", RECIPES)
def test_the_update_compiled_ahead_is_the_graph_the_run_steps_with_and_changes_nothing(recipe, monkeypatch):
    """`Learner.compile_ahead` (a run builds its update's graph while the collector process builds the worlds'):
    one graph, which the real minibatches then run without a recompile, and the weights, the optimizer's state,
    the memory's priorities and the random generator as they were. Traced by dynamo with a counting backend
    (inductor's build would take a minute); its guards are what decides a recompile."""
    from torch._dynamo.testing import CompileCounter

    algo = DQNConfig(batch_size=64, updates_per_batch=4, hard_every=3, **RECIPES[recipe])
    network, loss, optimizer, updater, lr_schedule, average, replay = learning_setup(algo)
    counter, compile_ = CompileCounter(), torch.compile
    monkeypatch.setattr(torch, "compile", lambda fn, **kwargs: compile_(fn, backend=counter, **kwargs))
    torch._dynamo.reset()
    try:
        learner = Learner(network, loss, optimizer, updater, replay, algo, lr_schedule, average, compile=True)
        before = [{k: v.clone() for k, v in module.state_dict().items()} for module in (network, loss)]
        priorities, rng = replay.sampler.priorities.clone() if algo.prioritized else None, torch.get_rng_state()
        learner.compile_ahead(make_env(make_scenario("dynamic"), 3, seed=0), make_transitions(algo))
        assert counter.frame_count == 1
        after = [module.state_dict() for module in (network, loss)]
        assert all(torch.equal(v, b[k]) for b, a in zip(before, after, strict=True) for k, v in a.items())
        assert not optimizer.state and torch.equal(torch.get_rng_state(), rng)
        assert not algo.prioritized or torch.equal(replay.sampler.priorities, priorities)
        with torch._dynamo.config.patch(error_on_recompile=True):
            losses = [learner.step(minibatch) for _ in range(2) for minibatch in learner.minibatches()]
        assert counter.frame_count == 1 and torch.stack(losses).isfinite().all()
        assert not torch.equal(network.state_dict()["head.weight"], before[0]["head.weight"])
    finally:
        torch._dynamo.reset()

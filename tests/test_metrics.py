"""The collision index and the figures of metrics.md against hand-computed values and scripted runs."""

import math

import numpy as np
import pandas as pd
import pytest
import scipy.stats
import torch

from qnav.eval import evaluate
from qnav.eval.metrics import collision_index, episode_table, step_figures, with_intervals
from qnav.eval.rollout import record_rollout
from qnav.sim import World, make_scenario


def test_collision_index_hand_values():
    assert collision_index(0.0, 15) == 1.0
    assert collision_index(-3.0, 15) == 1.0  # overlap counts as contact
    assert collision_index(15.0, 15) == pytest.approx(math.exp(-2))  # exactly e^-2 at d_safe
    assert collision_index(7.5, 15) == pytest.approx(math.exp(-0.5))
    assert collision_index(float("inf"), 15) == 0.0
    d = np.linspace(0, 100, 50)
    assert np.all(np.diff(collision_index(d, 15)) < 0)  # monotone
    assert torch.allclose(collision_index(torch.tensor([0.0, 15.0]), 15), torch.tensor([1.0, math.exp(-2)]))


def scripted_steps():
    # two episodes of world 0: one ends by contact at step 3, one runs 2 steps unfinished
    return pd.DataFrame(
        {
            "clearance": [30.0, 10.0, -1.0, 20.0, 5.0],
            "caught": [1, 0, 0, 2, 0],
            "contacts": [0, 0, 1, 0, 0],
            "reward": [1.0, 0.0, -1.0, 2.0, 0.0],
            "done": [False, False, True, False, False],
            "episode": [0, 0, 0, 1, 1],
        }
    )


def test_step_figures_on_a_scripted_trajectory():
    f = step_figures(scripted_steps(), safety_distance=15)
    assert f["targets_per_1k"] == pytest.approx(1000 * 3 / 5)
    assert f["contacts_per_1k"] == pytest.approx(1000 * 1 / 5)
    assert f["reward_per_step"] == pytest.approx(2 / 5)
    assert f["safety_rate"] == pytest.approx(2 / 5)  # 30 and 20 are >= 15
    ci = [math.exp(-(c**2) / (2 * 7.5**2)) for c in (30, 10, 0, 20, 5)]
    assert f["collision_index_mean"] == pytest.approx(np.mean(ci)) and f["collision_index_max"] == 1.0
    assert f["collision_index_violation_rate"] == pytest.approx(3 / 5)  # 10, contact and 5 have CI > 0.14
    assert f["min_clearance"] == -1.0
    assert f["episode_return"] == 0.0 and f["episode_length"] == 3 and f["episodes_without_contact"] == 0.0
    episodes = episode_table(scripted_steps())
    assert episodes["finished"].tolist() == [True, False] and episodes["targets"].tolist() == [1, 2]
    assert "still_rate" not in f  # no `moved` column
    moved = scripted_steps().assign(moved=[0.5, 2.0, 0.0, 3.0, 1.0])
    assert step_figures(moved, safety_distance=15)["still_rate"] == pytest.approx(2 / 5)  # 1.0 px is moving


@pytest.mark.heavy
def test_still_rate_sees_a_robot_pressed_against_a_wall():
    """Pushing right for good ends against a wall, where `wall_contact: stop` keeps the robot still; alternating
    left and right hovers on the spot. Driving round a small loop keeps it moving."""
    scenario = make_scenario("stationary", n_targets=5, n_obstacles=0, max_steps=300)

    def still_rate(policy):
        return evaluate(scenario, policy, num_envs=4, steps=300, seeds=(0,)).figures["still_rate"]

    def scripted(actions):  # action k of the cycle on tick k (mod its length), in every world
        clock = iter(range(10**6))
        return lambda obs: torch.full(obs.shape[:1], actions[next(clock) % len(actions)], dtype=torch.long)

    assert still_rate(scripted([1])) > 0.5  # right until the wall
    assert still_rate(scripted([0, 1])) > 0.9  # left, right: hovering
    assert still_rate(scripted([1] * 8 + [3] * 8 + [0] * 8 + [2] * 8)) < 0.2  # a square: right, down, left, up


@pytest.mark.parametrize("values", [[1.0, 3.0], [0.5, 0.7, 0.2], [3.0, 1.0, 4.0, 1.0, 5.0]])
def test_t_intervals_match_scipy(values):
    out = with_intervals([{"a": v} for v in values])
    low, high = scipy.stats.t.interval(0.95, len(values) - 1, loc=np.mean(values), scale=scipy.stats.sem(values))
    assert out["a"] == pytest.approx(np.mean(values)) and out["a_n"] == len(values)
    assert out["a_ci95"] == pytest.approx((high - low) / 2)
    assert out["a_ci95"] > 1.96 * np.std(values, ddof=1) / math.sqrt(len(values))  # wider than the normal one


def test_extremes_are_extremes_over_seeds():
    rng = np.random.default_rng(0)
    frames = [scripted_steps().assign(clearance=rng.normal(20, 10, 5)) for _ in range(4)]
    per_seed = [step_figures(f, safety_distance=15) for f in frames]
    out = with_intervals(per_seed)
    everything = pd.concat(frames)  # brute force: every step of every seed at once
    assert out["min_clearance"] == everything["clearance"].min()
    assert out["collision_index_max"] == pytest.approx(collision_index(everything["clearance"].to_numpy(), 15).max())
    assert "min_clearance_ci95" not in out and out["min_clearance_n"] == 4
    assert out["targets_per_1k_ci95"] == 0.0  # the same events in every seed: no spread


class ScriptedWorld:
    """A stand-in for `World` whose episodes have scripted lengths and outcomes, one script per world: a list
    of (length, outcome) with outcome "contact", "goal" or "timeout"; after the script it repeats timeouts."""

    def __init__(self, scripts, max_steps):
        self.scripts, self.max_steps = [list(s) for s in scripts], max_steps
        self.device = torch.device("cpu")
        self.obs = torch.zeros(len(scripts), 152)
        self.robot_pos = torch.zeros(len(scripts), 2)
        self.age = [0] * len(scripts)

    def _current(self, i):
        return self.scripts[i][0] if self.scripts[i] else (self.max_steps, "timeout")

    def step(self, action):
        from types import SimpleNamespace

        n = len(self.scripts)
        out = {k: torch.zeros(n, dtype=torch.bool) for k in ("terminated", "truncated", "reached")}
        out |= {k: torch.zeros(n) for k in ("caught", "contacts", "reward")}
        for i in range(n):
            self.age[i] += 1
            length, outcome = self._current(i)
            if self.age[i] == length:
                if outcome == "contact":
                    out["terminated"][i], out["contacts"][i], out["reward"][i] = True, 1.0, -1.0
                elif outcome == "goal":
                    out["terminated"][i], out["reached"][i], out["reward"][i] = True, True, 1.0
                else:
                    out["truncated"][i] = True
        self.robot_pos = self.robot_pos + 1.0  # moves sqrt(2) per tick
        return SimpleNamespace(clearance=torch.full((n,), 50.0), **out)

    def reset(self, mask):
        for i in mask.nonzero().flatten().tolist():
            if self.scripts[i]:
                self.scripts[i].pop(0)
            self.age[i] = 0


def test_whole_episodes_are_counted_past_the_window():
    # window of 10 ticks, max_steps 8. World 0: contact at 3, goal at 4, then an episode from tick 8 that runs
    # to its timeout at tick 15. World 1: timeout at 8, then a contact episode from tick 9 ending at tick 14.
    # World 2: one episode of 10 ticks (goal) ends exactly with the window: nothing starts inside it after.
    scripts = [[(3, "contact"), (4, "goal")], [(8, "timeout"), (6, "contact")], [(10, "goal")]]
    world = ScriptedWorld(scripts, max_steps=8)
    frame, _ = record_rollout(world, lambda obs: torch.zeros(obs.shape[0], dtype=torch.long), steps=10, goal_task=True)
    episodes = episode_table(frame)
    assert sorted(episodes["length"].tolist()) == [3, 4, 6, 8, 8, 10]
    assert episodes["finished"].all()  # the run-on lets every counted episode end
    f = step_figures(frame, safety_distance=15)
    assert f["episodes"] == 6 and f["episode_length"] == pytest.approx(39 / 6)
    assert f["success_rate"] == pytest.approx(2 / 6) and f["collision_rate"] == pytest.approx(2 / 6)
    assert f["timeout_rate"] == pytest.approx(2 / 6)
    assert f["success_rate"] + f["collision_rate"] + f["timeout_rate"] == pytest.approx(1)
    assert f["episodes_without_contact"] == pytest.approx(4 / 6)
    assert f["time_to_goal"] == pytest.approx(7) and f["path_length"] == pytest.approx(7 * math.sqrt(2))
    assert frame["in_window"].sum() == 30  # step figures: the window's 3 x 10 rows only
    assert f["contacts_per_1k"] == pytest.approx(1000 * 1 / 30)  # world 1's contact at tick 14 is past it
    assert frame.loc[~frame["in_window"], "step"].max() == 15


def test_a_burn_in_leaves_the_episode_in_progress_uncounted():
    world = ScriptedWorld([[(5, "contact"), (3, "goal"), (4, "contact")]], max_steps=20)
    # burn-in of 2 ticks: the first episode started before the window and is not counted
    frame, _ = record_rollout(world, lambda obs: torch.zeros(1, dtype=torch.long), steps=7, burn_in=2, goal_task=True)
    episodes = episode_table(frame)
    assert episodes["length"].tolist() == [3, 4]  # window ticks 4-6, and 7-10 (its last tick, then the run-on)
    assert frame["step"].max() == 10
    assert step_figures(frame, 15)["success_rate"] == 0.5


@pytest.mark.heavy
def test_evaluation_counts_the_simulators_events():
    scenario = make_scenario("stationary", n_targets=10, n_obstacles=10, max_steps=120)
    seen = {"caught": 0, "contacts": 0}

    def policy(obs):
        return torch.ones(obs.shape[0], dtype=torch.long)

    result = evaluate(scenario, policy, num_envs=4, steps=200, seeds=(0, 1))
    window = result.steps[result.steps["in_window"]]
    assert len(window) == 2 * 4 * 200 and result.figures["robot_ticks"] == 2 * 4 * 200
    assert result.episodes["finished"].all()  # whole episodes: each world ran on until its last one ended
    from qnav.eval.rollout import EVAL_SEED_OFFSET

    for seed in (0, 1):  # the same worlds, stepped by hand, give the same counts
        world = World(scenario, 4, seed=EVAL_SEED_OFFSET + seed)
        for _ in range(200):
            out = world.step(torch.ones(4, dtype=torch.long))
            seen["caught"] += int(out.caught.sum())
            seen["contacts"] += int(out.contacts.sum())
            world.reset(out.terminated | out.truncated)
    assert window["caught"].sum() == seen["caught"] and window["contacts"].sum() == seen["contacts"]


def test_item_accounting_flags_a_drifting_stock_and_not_noise():
    from qnav.eval.metrics import item_accounting

    rng = np.random.default_rng(0)
    worlds, ticks = 16, 4000
    frame = pd.DataFrame({"world": np.repeat(np.arange(worlds), ticks)})
    for kind, eaten in (("targets", "caught"), ("obstacles", "contacts")):
        frame[f"{kind}_added"] = rng.binomial(1, 0.01, len(frame))
        frame[eaten] = rng.binomial(1, 0.005, len(frame))
        frame[f"{kind}_aged"] = rng.binomial(1, 0.005, len(frame))  # in the mean, as many go as come
    steady = item_accounting(frame)
    assert steady["flow_balanced"] == 1.0 and steady["targets_added_per_1k"] == pytest.approx(10, rel=0.1)
    assert steady["targets_stock_change_per_1k"] == pytest.approx(
        1000 * (frame["targets_added"] - frame["caught"] - frame["targets_aged"]).mean()
    )
    frame["obstacles_aged"] = rng.binomial(1, 0.01, len(frame))  # the obstacle stock falls: 5 per 1k of a supply of 10
    falling = item_accounting(frame)
    assert falling["flow_balanced"] == 0.0 and falling["obstacles_stock_change_per_1k"] < -4

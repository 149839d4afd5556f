"""`python -m qnav.eval.rerun`: an arm against itself in an earlier report, paired over training seeds."""

import numpy as np
import pandas as pd
import pytest

from qnav.eval import rerun


def report(shift: dict[int, float], seeds=(1000, 1001, 1002), train_seeds=(0, 1, 2)) -> pd.DataFrame:
    """A scores.csv: the arm's figures per (training seed, report seed), reward shifted per training seed."""
    rows = []
    for t in train_seeds:
        for s in seeds:
            base = 0.03 + 0.001 * t + 0.0001 * (s - 1000)
            figures = {metric: 1.0 + t for metric in rerun.FIGURES}
            rows.append({**figures, "reward_per_step": base + shift.get(t, 0.0), "seed": s, "train_seed": t})
    frame = pd.DataFrame(rows)
    frame["method"], frame["scenario"] = "dqn", "dynamic"
    return frame


def test_the_difference_is_paired_by_training_seed():
    before, after = report({}), report({0: 0.002, 1: 0.003, 2: 0.004})
    diffs = {d.metric: d for d in rerun.compare(before, after, "dqn", "dynamic")}
    reward = diffs["reward_per_step"]
    assert (reward.n, reward.over) == (3, "training seeds")
    assert reward.mean == pytest.approx(0.003)
    # the seeds' own spread (0.001 per training seed) cancels in the pairs: only the shifts' spread is left
    assert reward.half_width == pytest.approx(4.303 * np.std([0.002, 0.003, 0.004], ddof=1) / np.sqrt(3), rel=1e-3)
    assert reward.verdict == "dqn after beats dqn before"
    assert diffs["contacts_per_1k"].verdict == "no difference shown"
    table = rerun.markdown(before, after, "dqn", "dynamic")
    assert "| reward_per_step | 0.0341 | 0.0311 | 0.003 ± 0.0025 (n = 3), over training seeds |" in table


def test_reports_on_other_seeds_are_refused():
    with pytest.raises(ValueError, match="other seeds"):
        rerun.compare(report({}), report({}, seeds=(1000, 1001, 1003)), "dqn", "dynamic")
    with pytest.raises(ValueError, match="other seeds"):
        rerun.compare(report({}), report({}, train_seeds=(0, 1)), "dqn", "dynamic")
    with pytest.raises(ValueError, match="no scores of arm 'ppo'"):
        rerun.compare(report({}), report({}), "ppo", "dynamic")

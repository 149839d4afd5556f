"""One arm of a study against the same arm in another copy of its report (an earlier commit's, another machine's),
paired over training seeds on the report seeds both were judged on, by metrics.md's test:

    python -m qnav.eval.rerun BEFORE.csv AFTER.csv [--arm dqn] [--scenario dynamic]

BEFORE and AFTER are `scores.csv` files of one study (`git show <commit>:docs/results/studies/<study>/scores.csv`
gives a published one). It answers "did this change of code (a kernel, a torch version) change what the recipe
learns?" without training the earlier side again: training seed i after is paired with training seed i before.
"""

from __future__ import annotations

import argparse

import pandas as pd

from qnav.eval.stats import PairedDifference, format_interval, paired_difference

FIGURES = ("reward_per_step", "targets_per_1k", "contacts_per_1k", "safety_rate", "collision_index_mean")


def scores(frame: pd.DataFrame, arm: str, scenario: str, metric: str) -> pd.DataFrame:
    """The arm's `metric` as a (training seeds x report seeds) table."""
    rows = frame[(frame["method"] == arm) & (frame["scenario"] == scenario)]
    if rows.empty:
        raise ValueError(f"no scores of arm {arm!r} on scenario {scenario!r}")
    return rows.pivot(index="train_seed", columns="seed", values=metric).sort_index().sort_index(axis=1)


def compare(before: pd.DataFrame, after: pd.DataFrame, arm: str, scenario: str) -> list[PairedDifference]:
    """`after - before` per figure, paired over training seeds; both must hold the same training and report seeds."""
    out = []
    for metric in FIGURES:
        a, b = scores(after, arm, scenario, metric), scores(before, arm, scenario, metric)
        if list(a.index) != list(b.index) or list(a.columns) != list(b.columns):
            raise ValueError(
                f"the two reports judged {arm} on other seeds: training seeds {list(b.index)} vs {list(a.index)}, "
                f"report seeds {list(b.columns)} vs {list(a.columns)}"
            )
        out.append(paired_difference(metric, f"{arm} after", a.to_numpy(), f"{arm} before", b.to_numpy()))
    return out


def markdown(before: pd.DataFrame, after: pd.DataFrame, arm: str, scenario: str) -> str:
    lines = [
        f"| {scenario}: {arm} | after | before | after - before (95% t, paired) | verdict |",
        "|---|---:|---:|---:|---|",
    ]
    for diff in compare(before, after, arm, scenario):
        means = [scores(f, arm, scenario, diff.metric).to_numpy().mean() for f in (after, before)]
        interval = format_interval(diff.mean, diff.half_width, diff.n)
        lines.append(
            f"| {diff.metric} | {means[0]:.4g} | {means[1]:.4g} | {interval}, over {diff.over} | {diff.verdict} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m qnav.eval.rerun", description=__doc__.split("\n\n")[0])
    parser.add_argument("before", help="the earlier scores.csv")
    parser.add_argument("after", help="the later scores.csv")
    parser.add_argument("--arm", default="dqn")
    parser.add_argument("--scenario", default="dynamic")
    args = parser.parse_args(argv)
    try:
        print(markdown(pd.read_csv(args.before), pd.read_csv(args.after), args.arm, args.scenario))
    except (OSError, ValueError, KeyError) as error:
        parser.exit(2, f"{parser.prog}: {error}\n")


if __name__ == "__main__":
    main()

"""The tables and curves of docs/results/agent.md, from `qnav train` run dirs (and `qnav evaluate` run dirs for
the baselines) under outputs/.

Each training run's figure is its final evaluation (3 evaluation seeds x 64 worlds x 1000 steps, seeds.csv);
a recipe's figure is the mean over its training seeds with a 95% Student's t interval over them (metrics.md:
a brain is one draw). Usage: `.venv/bin/python docs/results/agent.py [scenario] [set]`, a set of SETS or
`final` (edit the sets to what was run).
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from qnav.eval.metrics import t_half_width
from qnav.eval.plots import save_figure, subplots

OUT = Path(__file__).parent
FIGURES = ["reward_per_step", "targets_per_1k", "contacts_per_1k", "safety_rate", "still_rate"]  # if evaluated
DIGITS = {
    "reward_per_step": ".4f",
    "targets_per_1k": ".2f",
    "contacts_per_1k": ".2f",
    "safety_rate": ".3f",
    "still_rate": ".3f",
}

# label -> (the overrides on top of the defaults before 2026-12-16, its run dirs: one per training seed).
# The defaults before: paper_linear network, 24 updates of 256 per 2048 frames, n_step 1, 5M frames, workers 0.
BEFORE = "network=paper_linear algo.batch_size=256 algo.updates_per_batch=24 algo.n_step=1 algo.total_frames=5000000"
RECIPES: dict[str, tuple[str, list[str]]] = {
    "B: + one collector process": ("collector.workers=1", ["outputs/probe/w1_s0"]),
    "C: B + 3-step returns": ("collector.workers=1 algo.n_step=3", ["outputs/probe/w1_n3_s0"]),
    "D: C + 12 x 512 per batch, 8M frames": (
        "collector.workers=1 algo.n_step=3 algo.batch_size=512 algo.updates_per_batch=12 algo.total_frames=8000000",
        ["outputs/probe/e3_s0"],
    ),
    "E: D + dueling ReLU 256-256": (
        "network=dueling (+ D's)",
        ["outputs/probe/e4_s0", "outputs/train/new_s1", "outputs/train/new_s2"],
    ),
    "G: E trained with 3x the safety penalty (the defaults)": (
        "shaping.safety_scale=3 (+ E's)",
        ["outputs/probe/shape3_s0", "outputs/probe/shape3_s1", "outputs/probe/shape3_s2"],
    ),
    "H: G in 2M frames (a 5-minute run)": (
        "algo.total_frames=2000000",
        ["outputs/probe/five_min", "outputs/probe/five_min_s1", "outputs/probe/five_min_s2"],
    ),
}
# The ablation: each lever of the defaults turned off (or a new one on), one at a time, in the 2M-frame (5-minute)
# run, up to 3 seeds each (outputs/ablation/<stem>_s<seed>; the defaults' seed 0 is session 7's collector check).
ABLATION_RUNS = {
    "the defaults in 2M frames (H)": ("algo.total_frames=2000000", "base"),
    "one-step targets (n-step off)": ("algo.n_step=1", "n1"),
    "the paper's network (dueling ReLU off)": ("network=paper_linear", "paperlin"),
    "unshaped (safety shaping off)": ("shaping.safety_scale=1", "unshaped"),
    "one sample per frame (8 x 256 per batch)": ("algo.batch_size=256 algo.updates_per_batch=8", "ratio1"),
    "+ prioritised replay (on)": ("algo.prioritized=true", "per"),
    "+ a cosine learning-rate schedule (on)": ("algo.lr_schedule=cosine", "lrcos"),
}
ABLATION = {
    label: (overrides, [f"outputs/ablation/{stem}_s{seed}" for seed in (0, 1, 2)])
    for label, (overrides, stem) in ABLATION_RUNS.items()
}
ABLATION["the defaults in 2M frames (H)"][1][0] = "outputs/probe/pipelined_h_s0"
# WaterWorld (2026-12-19): the recipe before (an MLP, gamma 0.9, 8M frames; the brain shipped until then, evaluated
# again as a baseline below) and the defaults' network and gamma in 2M frames (experiment=waterworld since then).
WATERWORLD = {
    "the defaults' dueling network and gamma 0.98, 2M frames (experiment=waterworld)": (
        "experiment=waterworld",
        ["outputs/s11/ww_duel_g98_2m", "outputs/s11/ww_default_s1", "outputs/s11/ww_default_s2"],
    ),
    "the same in 6M frames": ("experiment=waterworld algo.total_frames=6000000", ["outputs/s11/ww_duel_g98_6m"]),
}  # (outputs/s11/ww_duel_g98_ob3_2m, trained and evaluated with a contact cost of 3: agent.md gives its figures)
# Stationary (2026-12-20): the preset's own shaping (conf/shaping/stationary.yaml) with the idle cost, and before it.
STATIONARY = {
    "the defaults since 2026-12-20 (conf/shaping/stationary.yaml: the idle cost)": (
        "scenario=stationary",
        ["outputs/s12/st_idle05", "outputs/s12/st_default_s1", "outputs/s12/st_default_s2"],
    ),
    "the same with twice the flat step cost and twice the contact cost": (
        "shaping.safety_step=0.6 shaping.obstacle_scale=10",
        ["outputs/s12/st_idle05_step6_ob10"],
    ),
    "without the idle cost (the best recipe of 2026-12-19)": (
        "shaping.idle_step=0",
        ["outputs/s11/st_x10_step3_ob5", "outputs/s11/st_x10_step3_ob5_s1", "outputs/s11/st_x10_step3_ob5_s2"],
    ),
}
# Stationary (2026-12-20, later): the squared TD error, and the shaping it makes worth raising (overrides on top of
# the defaults since then, conf/shaping/stationary.yaml).
IDLE_RECIPE = "algo.loss=smooth_l1 shaping.safety_step=0.3 shaping.idle_step=0.05"
STATIONARY_SEEDS = [f"outputs/s13/{run}" for run in ("st_l2_step6_idle10", *(f"st_new_s{s}" for s in range(1, 5)))]
STATIONARY_7M = [f"outputs/s14/st7m_s{seed}" for seed in (0, 1, 2)]  # the defaults since session 14: 7M frames
STATIONARY_COSINE = [f"outputs/s15/st_cos_s{seed}" for seed in (0, 1, 2)]  # session 15: + algo.lr_schedule=cosine
STATIONARY_EMA = [f"outputs/s16/ema_s{seed}" for seed in (0, 1, 2)]  # session 16: + algo.ema_decay (the defaults)
WATERWORLD_EMA = [f"outputs/s16/ww_ema_s{seed}" for seed in (0, 1, 2)]  # session 16: + algo.ema_decay (the defaults)
STATIONARY_LOSS = {
    "the defaults since 2026-12-20, later (squared TD error, 0.6 per unsafe step, 0.1 per idle step), 8M frames": (
        "scenario=stationary algo.total_frames=8000000",
        STATIONARY_SEEDS[:3],
    ),
    "the same over 5 training seeds (seeds 3 and 4 added)": (
        "scenario=stationary algo.total_frames=8000000",
        STATIONARY_SEEDS,
    ),
    "the same in 7M frames (the defaults since, 3 new runs of seeds 0-2)": ("scenario=stationary", STATIONARY_7M),
    "the same with a cosine learning-rate schedule (to 0.1 x lr)": (
        "scenario=stationary algo.lr_schedule=cosine",
        STATIONARY_COSINE,
    ),
    "the 7M defaults with a moving average of the weights (the defaults since 2026-12-21)": (
        "scenario=stationary algo.ema_decay=0.9995",
        STATIONARY_EMA,
    ),
    "the same with 0.05 per idle step": ("shaping.idle_step=0.05", ["outputs/s13/st_l2_step6"]),
    "the same with 0.3 per unsafe step and 0.05 per idle step": (
        "shaping.safety_step=0.3 shaping.idle_step=0.05",
        ["outputs/s13/st_l2"],
    ),
    "the idle-cost recipe before (smooth L1, 0.3 per unsafe step, 0.05 per idle step)": (
        IDLE_RECIPE,
        ["outputs/s12/st_idle05", "outputs/s12/st_default_s1", "outputs/s12/st_default_s2"],
    ),
    "the idle-cost recipe before with prioritised replay, in 6M frames": (
        f"{IDLE_RECIPE} algo.prioritized=true algo.total_frames=6000000",
        ["outputs/s13/st_per_6m"],
    ),
}
# The final table (`final`): what a plain `qnav train` (with the preset) gives, against every baseline, per preset.
FINAL = {
    "dynamic": RECIPES["G: E trained with 3x the safety penalty (the defaults)"][1],
    "stationary": STATIONARY_EMA,
    "waterworld": WATERWORLD_EMA,
}
CURVELESS = {"C: B + 3-step returns"}  # trained before the fix that logs per-tick rewards with n-step returns
BASELINES = {  # `qnav evaluate` on the final evaluation's seeds [0, 1, 2], 64 worlds x 1000 steps
    "random": "outputs/baselines/random_{scenario}",
    "greedy": "outputs/baselines/greedy_{scenario}",
    "potential field": "outputs/baselines/potential_field_{scenario}",
    "tabular Q (`qnav train algo=tabular_q`)": "outputs/baselines/tabular_q_{scenario}/eval_{scenario}",
    "the brain shipped before (waterworld: MLP, gamma 0.9, 8M frames)": "outputs/baselines/shipped_{scenario}",
}
FINAL_BASELINES = ("random", "greedy", "potential field", "tabular Q (`qnav train algo=tabular_q`)")
SETS = {
    "levers": RECIPES,
    "ablation": ABLATION,
    "waterworld": WATERWORLD,
    "stationary": STATIONARY,
    "stationary_loss": STATIONARY_LOSS,
}


def run_figures(run: Path, scenario: str) -> dict[str, float]:
    """One run's final evaluation (mean over its evaluation seeds) and its training time and throughput."""
    seeds = pd.read_csv(run / f"eval_{scenario}" / "seeds.csv")
    figures = {k: float(seeds[k].mean()) for k in FIGURES if k in seeds}
    log = (run / "train.log").read_text() if (run / "train.log").exists() else ""
    if m := re.search(r"trained (\d+) frames, (\d+) updates in (\d+) s", log):
        frames, updates, seconds = map(int, m.groups())
        figures |= {"frames": frames, "train_s": seconds}
        figures |= {"frames_per_s": frames / seconds, "updates_per_s": updates / seconds}
    return figures


def pooled(rows: list[dict[str, float]]) -> dict[str, str]:
    """Mean ± t half-width over training seeds, per figure."""
    cells = {}
    for key in [*FIGURES, "train_s", "frames_per_s", "updates_per_s"]:
        values = [r[key] for r in rows if key in r]
        if not values:
            continue
        half = t_half_width(values)
        digits = DIGITS.get(key, ",.0f")
        cells[key] = f"{np.mean(values):{digits}}" + ("" if np.isnan(half) else f" ± {half:{digits}}")
    cells["n"] = str(len(rows))
    return cells


def wall_curves(runs: list[Path], ax, label: str) -> None:
    """Training reward per step (at the behaviour's epsilon) against wall-clock minutes, mean and band over seeds."""
    grid = np.linspace(0, 15, 61)
    curves = []
    for run in runs:
        history = pd.read_csv(run / "learning_curves.csv")
        minutes = history["frames"] / history["frames_per_s"] / 60
        smooth = history["reward_per_step"].rolling(25, min_periods=1).mean()
        curves.append(np.interp(grid, minutes, smooth, right=np.nan))
    curves = np.array(curves)
    mean = np.nanmean(curves, axis=0)
    (line,) = ax.plot(grid, mean, label=f"{label} ({len(runs)} seeds)")
    ax.fill_between(grid, np.nanmin(curves, axis=0), np.nanmax(curves, axis=0), color=line.get_color(), alpha=0.2)


def main(scenario: str = "dynamic", which: str = "levers") -> None:
    """`levers`: RECIPES, one after another, and agent_curves_<scenario>.png; `ablation`: ABLATION; `waterworld`:
    WATERWORLD (with scenario waterworld); `stationary`: STATIONARY (with scenario stationary); `final`: the
    defaults on `scenario` against every baseline (no curves)."""
    rows = []
    fig, ax = subplots(figsize=(9, 4.5))
    recipes = {"the defaults (`qnav train`)": ("", FINAL[scenario])} if which == "final" else SETS[which]
    for label, (overrides, dirs) in recipes.items():
        runs = [Path(d) for d in dirs if (Path(d) / f"eval_{scenario}" / "seeds.csv").exists()]
        if not runs:
            print(f"skipping {label}: no finished runs", file=sys.stderr)
            continue
        figures = pooled([run_figures(run, scenario) for run in runs])
        rows.append({"recipe": label, "overrides": f"`{overrides}`" if overrides else "", **figures})
        if label not in CURVELESS and which != "final":
            wall_curves(runs, ax, label.split(":")[0])
    for label, folder in BASELINES.items():
        if which == "final" and label not in FINAL_BASELINES:
            continue
        path = Path(folder.format(scenario=scenario)) / "seeds.csv"
        if not path.exists():
            print(f"skipping {label}: no {path}", file=sys.stderr)
            continue
        seeds = pd.read_csv(path)
        cells = {
            k: f"{seeds[k].mean():{DIGITS[k]}} ± {t_half_width(seeds[k]):{DIGITS[k]}}" for k in FIGURES if k in seeds
        }
        rows.append({"recipe": f"{label} (± over evaluation seeds)", **cells})
    table = pd.DataFrame(rows).fillna("")
    print(table.to_markdown(index=False))
    if which == "final":
        return
    ax.set_xlabel("wall-clock minutes of training (compilation excluded)")
    ax.set_ylabel("reward per step while training")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    suffix = {"ablation": "_ablation", "stationary_loss": "_loss"}.get(which, "")
    save_figure(fig, OUT / f"agent_curves_{scenario}{suffix}.png")


if __name__ == "__main__":
    main(*sys.argv[1:])

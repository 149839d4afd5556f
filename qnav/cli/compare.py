"""`qnav compare`: the runs of a sweep, an experiment or a filter side by side, as a table and a chart."""

from __future__ import annotations

from pathlib import Path

import mlflow

from qnav import tracking
from qnav.cli.app import hydra_app, run_dir
from qnav.cli.schema import CompareConfig
from qnav.eval.compare import bar_chart, pool_seeds, recipe_label, search, table


@hydra_app("compare")
def main(cfg: CompareConfig) -> None:
    mlflow.set_tracking_uri(cfg.tracking.tracking_uri or tracking.default_tracking_uri())
    tracking.mark_stale_runs()  # a run whose process died shows as KILLED, not as RUNNING
    runs = search(cfg.experiments, cfg.filter, dict(cfg.tags), cfg.sweep, list(cfg.run_ids))
    if runs.empty:
        print("qnav compare: no runs match")
        return
    frame = table(runs, list(cfg.metrics), list(cfg.columns))
    out = run_dir()
    frame.to_csv(out / f"{cfg.output}.csv", index=False)
    markdown = frame.to_markdown(index=False, floatfmt=".4g")
    (out / f"{cfg.output}.md").write_text(markdown + "\n")
    print(markdown)
    if cfg.plot:
        print(f"chart: {bar_chart(frame, list(cfg.metrics), out / f'{cfg.output}.png')}")
    print(f"table: {out / cfg.output}.csv, .md")
    recipes = recipe_label(runs, tuple(cfg.pool_ignore))
    if cfg.pool and recipes.nunique() < len(runs):  # some runs differ only in their training seed: pool them
        values = runs.rename(columns=lambda c: c.removeprefix("metrics."))
        seeds = runs["params.seed"] if "params.seed" in runs.columns else None
        pooled = pool_seeds(values, recipes, list(cfg.metrics), seeds)
        stem = out / f"{cfg.output}_pooled"
        pooled.to_csv(f"{stem}.csv", index=False)
        markdown = pooled.to_markdown(index=False, floatfmt=".4g")
        note = "Pooled over training seeds: mean over runs, ± a 95% t interval over them (n runs)."
        Path(f"{stem}.md").write_text(f"{note}\n\n{markdown}\n")
        print(f"\n{note}\n{markdown}")
        if cfg.plot:
            bar_chart(pooled.assign(run_id=pooled["recipe"]), list(cfg.metrics), f"{stem}.png", label="recipe")
        print(f"pooled: {stem}.csv, .md")

"""`qnav report`: brains and baselines on the paper's scenarios: a results table, Fig. 5 per scenario, GIFs."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

import mlflow
import pandas as pd
import torch

import qnav
from qnav import tracking
from qnav.agents.brain import BrainError, load_brain
from qnav.baselines import make_baseline
from qnav.baselines.tabular import TabularQ
from qnav.cli.app import fail, hydra_app, log
from qnav.cli.schema import ReportConfig
from qnav.eval import evaluate
from qnav.eval.plots import episode_pictures
from qnav.eval.summary import SUMMARY
from qnav.sim import make_scenario


@hydra_app("report")
def main(cfg: ReportConfig) -> None:
    torch.set_num_threads(cfg.threads)
    scenarios = {name: make_scenario(name, **cfg.overrides) for name in cfg.scenarios}
    brains, tables = {}, {}  # every brain and table checked against every scenario before any work
    for label, location in cfg.brains.items():
        tracking.point_at_store(cfg.tracking.tracking_uri, location)
        try:
            brains[label] = load_brain(location)
            for scenario in scenarios.values():
                brains[label].check_compatible(scenario)
        except (FileNotFoundError, BrainError, mlflow.exceptions.MlflowException) as error:
            fail(f"brains.{label}: {error}")
    for label, folder in cfg.tables.items():
        try:
            tables[label] = {name: TabularQ.load(folder, scenario) for name, scenario in scenarios.items()}
        except (FileNotFoundError, BrainError) as error:
            fail(f"tables.{label}: {error}")
    out = Path(cfg.output)
    out.mkdir(parents=True, exist_ok=True)
    rows, per_seed, pictures = [], [], []
    for name, scenario in scenarios.items():
        policies = {label: brain.act for label, brain in brains.items()}
        policies.update({label: table[name].act for label, table in tables.items()})
        policies.update({b: make_baseline(b, scenario, gains=cfg.potential_field) for b in cfg.baselines})
        for label, policy in policies.items():
            log.info("%s on %s", label, name)
            result = evaluate(
                scenario,
                policy,
                cfg.num_envs,
                cfg.steps,
                tuple(cfg.seeds),
                record=cfg.steps,
                frame_every=cfg.gif_every if label in brains else 0,
                compile=cfg.compile_sim,
                progress=f"{label} on {name}" if cfg.progress else None,
            )
            rows.append({"scenario": name, "policy": label, **result.figures})
            per_seed.append(result.seed_table().assign(scenario=name, policy=label))
            if label in brains:
                title = f"{label} in the {name} scenario"
                pictures += episode_pictures(result.recording, scenario, title, out, f"_{name}_{label}")
    table = pd.DataFrame(rows)
    table.to_csv(out / "results.csv", index=False)
    pd.concat(per_seed, ignore_index=True).to_csv(out / "seeds.csv", index=False)  # what the intervals come from
    shown = ["scenario", "policy"]
    for key in SUMMARY:
        if key in table:
            if f"{key}_ci95" in table:  # extremes (min_clearance, collision_index_max) have no interval
                table[key] = [f"{v:.4g} ± {e:.2g}" for v, e in zip(table[key], table[f"{key}_ci95"], strict=True)]
            else:
                table[key] = [f"{v:.4g}" for v in table[key]]
            shown.append(key)
    markdown = table[shown].to_markdown(index=False)
    command = "qnav report " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    (out / "results.md").write_text(
        f"# Results: the paper's experiments\n\nMade by `{command}` (qnav {qnav.__version__}, commit "
        f"{tracking.git_commit()[:10]}); {len(cfg.seeds)} evaluation seeds x {cfg.num_envs} worlds x {cfg.steps} "
        f"steps per row; ± is a 95% Student's t interval over the {len(cfg.seeds)} seeds; `min_clearance` and "
        f"`collision_index_max` are the extremes over all of them; episode figures over whole episodes that started "
        f"inside the window.\n\n{markdown}\n"
    )
    experiment_id = tracking.setup_experiment(cfg.tracking.tracking_uri, cfg.tracking.experiment or "qnav-report")
    with tracking.tracked_run(experiment_id=experiment_id, run_name="report", tags={"qnav.command": "report"}):
        for path in [out / "results.csv", out / "seeds.csv", out / "results.md", *pictures]:
            mlflow.log_artifact(str(path))
    print(markdown)
    print(f"report in {out}")

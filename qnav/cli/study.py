"""`qnav study`: a question answered by the protocol of docs/metrics.md.

A study (`conf/study/<name>.yaml`) names learned arms (`qnav train` override lists), fixed baselines, the
training seeds and the scenarios to judge on, all before anything runs. The command

1. composes and checks every job's training config (a bad override ends it before anything exists);
2. trains the seeds each arm is missing, one `qnav train -m seed=...` per arm under the chosen Hydra launcher
   (basic, joblib, submitit_local, slurm), into `outputs/study/<name>/train/<arm>/s<seed>`; a finished run of
   the same config and commit is reused, a run killed after a checkpoint is resumed;
3. evaluates every brain and baseline on the same report seeds (`seeds`), each evaluation a child run;
4. writes the report (per-scenario tables, the paired comparisons, IQM and probability of improvement, CSVs,
   learning curves with bands over seeds, a reward-against-contacts scatter) into the study's parent run.

The MLflow tree: the study's parent run, under it one sweep per arm (its training runs under that) and the
evaluations.
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
from hydra import compose
from omegaconf import OmegaConf

from qnav.cli.app import fail, hydra_app, log
from qnav.cli.schema import StudyConfig, TrainConfig
from qnav.sim import ConfigError, ScenarioConfig, make_scenario
from qnav.sim.config import Task
from qnav.tracking.sweeps import STUDY_PARENT_ENV

CEILING = "oracle"  # the chase ceiling's row: a privileged planner (it reads the simulator's state)
GOAL_PRESET = "scenario=office_goal_static"  # a planner is checked against a goal scenario when it is composed
JOB_FILE = "study_job.json"  # a finished training job: its overrides, the commit that trained it, its run


def checked(config_name: str, overrides: list[str], where: str, shown: list[str] | None = None):
    """`config_name` composed with `overrides` and checked, as the command would compose it; exit 2 with one line
    naming `where` and the overrides (`shown`, if given) when it fails."""
    try:
        return OmegaConf.to_object(compose(config_name, overrides=list(overrides)))
    except Exception as error:  # Hydra's and OmegaConf's errors, and our ConfigError
        shown = list(overrides) if shown is None else shown
        fail(f"{where}: {' '.join(shown) or '(defaults)'}: {error}".splitlines()[0])


def arm_jobs(cfg: StudyConfig) -> dict[str, dict[int, tuple[list[str], TrainConfig]]]:
    """Every arm's training job per seed: its overrides and its composed, checked config (exit 2 if one fails)."""
    jobs: dict[str, dict[int, tuple[list[str], TrainConfig]]] = {}
    for arm, own in cfg.study.arms.items():
        jobs[arm] = {}
        overrides = [*cfg.study.train, *own]
        for seed in cfg.study.train_seeds:
            job = checked("train", [*overrides, f"seed={seed}"], f"study.arms.{arm}", shown=overrides)
            jobs[arm][seed] = (overrides, job)
    return jobs


def judged_scenarios(cfg: StudyConfig, jobs: dict) -> dict[str, ScenarioConfig]:
    """The scenarios every method is judged on: the named presets and the variants (scenario overrides composed
    as `qnav train` composes them), else the reference arm's training scenario."""
    scenarios = {}
    try:
        scenarios = {name: make_scenario(name) for name in cfg.study.scenarios}
    except (ConfigError, KeyError, ValueError) as error:
        fail(f"study.scenarios: {error}")
    for label, overrides in cfg.study.variants.items():
        scenarios[label] = checked("train", overrides, f"study.variants.{label}").scenario
    if scenarios:
        return scenarios
    if not jobs:
        fail("study.scenarios: a study of baselines alone names the scenarios to judge them on")
    reference = cfg.study.reference or next(iter(jobs))
    scenario = next(iter(jobs[reference].values()))[1].scenario
    return {scenario.name: scenario}


def code_state() -> tuple[str, bool]:
    from qnav import tracking

    return tracking.git_commit(), tracking.git_dirty()


def code_version() -> str:
    from qnav import tracking

    return tracking.code_version()


def same_code(marker: dict, commit: str, code: str) -> bool:
    """Whether a finished job's code is today's (`commit`, whose code version is `code`): the same code version,
    trained from a clean tree (a commit that changed only docs keeps its runs), or the same commit."""
    clean = not marker.get("dirty", True)
    return (clean and marker.get("code") == code) or marker["commit"] == commit


UNTRAINED = ("tracking", "resume", "progress")  # where a run logs, whether it resumed or drew a bar: not what it learns


def recipe(config: dict) -> dict:
    """A training config less `UNTRAINED`: what decides the brain (the same study may move its store)."""
    return {k: v for k, v in config.items() if k not in UNTRAINED}


def saved_config(job_dir: Path) -> dict | None:
    path = job_dir / "config.yaml"
    return recipe(OmegaConf.to_container(OmegaConf.load(path), resolve=True)) if path.exists() else None


def as_dict(job: TrainConfig) -> dict:
    return recipe(OmegaConf.to_container(OmegaConf.structured(job), resolve=True))


def job_state(job_dir: Path, job: TrainConfig, commit: str, retrain: bool, code: str | None = None) -> str:
    """`done` (reusable: the same config and code, `same_code`, finished), `resume` (a checkpoint of the same
    config), `stale` (something else is there), or `new`. `code`: this checkout's code version, if known."""
    if not job_dir.exists():
        return "new"
    same_config = saved_config(job_dir) == as_dict(job)
    marker = job_dir / JOB_FILE
    finished = marker.exists() and same_code(json.loads(marker.read_text()), commit, code or code_version())
    if same_config and not retrain and finished:
        return "done"
    if same_config and not retrain and (job_dir / "checkpoint.pt").exists() and not marker.exists():
        return "resume"
    return "stale"


def trained_artifact(job_dir: Path) -> Path | None:
    """The brain folder (or the Q-table's) that a finished training job left."""
    for name in ("brain", "tabular_q"):
        if (job_dir / name).is_dir():
            return job_dir / name
    return None


def train_arms(cfg: StudyConfig, jobs: dict, train_dir: Path, uri: str, experiment: str, parent: str) -> dict:
    """Train what is missing into `train_dir/<arm>/s<seed>`; returns {arm: {seed: job dir}} of every finished
    job. Exits 1 if a job failed."""
    (commit, dirty), code = code_state(), code_version()
    if dirty:
        log.warning("qnav's code has uncommitted changes: its runs are matched by commit %s alone", commit[:10])
    qnav = [sys.executable, "-m", "qnav.cli"]
    env = {**os.environ, STUDY_PARENT_ENV: parent}
    tracking = [f"tracking.tracking_uri={uri}", f"tracking.experiment={experiment}"]
    finished: dict[str, dict[int, Path]] = {}
    failed = []
    for arm, seeds in jobs.items():
        arm_dir = train_dir / arm
        todo = []
        for seed, (_, job) in seeds.items():
            job_dir = arm_dir / f"s{seed}"
            state = job_state(job_dir, job, commit, cfg.retrain, code)
            if state == "done":
                print(f"qnav: {arm} seed {seed}: reused ({job_dir})")
                continue
            if state == "stale":
                aside = job_dir.with_name(f"{job_dir.name}.stale-{time.strftime('%Y%m%d-%H%M%S')}")
                print(f"qnav: {arm} seed {seed}: another config or commit was there, moved to {aside.name}")
                job_dir.rename(aside)
            if state == "resume":
                print(f"qnav: {arm} seed {seed}: resuming the run killed in {job_dir}")
                code = subprocess.call([*qnav, "train", f"resume={job_dir}"], env=env)
                failed += [f"{arm} seed {seed}"] if code else []
                continue
            todo.append(seed)
        if todo:
            overrides = next(iter(seeds.values()))[0]
            command = [
                *qnav,
                "train",
                "-m",
                *overrides,
                *tracking,
                f"tracking.run_name={cfg.study.name}-{arm}",
                f"seed={','.join(map(str, todo))}",
                f"hydra.sweep.dir={arm_dir}",
                "hydra.sweep.subdir=s${seed}",
            ]
            if not cfg.progress:
                command.append("progress=false")
            if cfg.launcher != "basic":
                command += [f"hydra/launcher={cfg.launcher}", *cfg.launcher_overrides]
            print(f"qnav: training {arm}, seeds {todo}: {shlex.join(command[2:])}")
            if subprocess.call(command, env=env):
                failed.append(f"{arm} (seeds {todo})")
        for seed in seeds:
            job_dir = arm_dir / f"s{seed}"
            if trained_artifact(job_dir) is None:
                continue
            if not (job_dir / JOB_FILE).exists():
                marker = {"arm": arm, "seed": seed, "overrides": seeds[seed][0], "commit": commit, "dirty": dirty}
                marker["code"] = code
                (job_dir / JOB_FILE).write_text(json.dumps(marker, indent=1) + "\n")
            finished.setdefault(arm, {})[seed] = job_dir
    if failed:
        print(f"qnav: training failed for {', '.join(failed)}; rerun the same command to resume", file=sys.stderr)
        raise SystemExit(1)
    return finished


def make_policy(artifact: Path, scenario: ScenarioConfig, device: str, planner=None):
    """(policy, guide): the greedy policy of a brain folder or a Q-table folder, checked against the scenario, with
    `planner`'s navigator on a goal scenario (the guide the rollout steps; None: no path)."""
    from qnav.agents.brain import load_brain
    from qnav.baselines.tabular import TabularQ
    from qnav.planning import with_navigator

    if artifact.name == "tabular_q":
        return TabularQ.load(artifact, scenario).act, None
    brain = load_brain(artifact, device)
    brain.check_compatible(scenario)
    if planner is None:
        return brain.act, None
    return with_navigator(planner, brain.act, brain.network)


def fixed_method(label: str, overrides: list[str]):
    """A `study.methods` entry composed as `qnav evaluate` composes it: (policy kind, planner config, gains)."""
    from qnav.cli.schema import PolicyKind
    from qnav.planning import PLANNERS

    composed = checked("evaluate", [GOAL_PRESET, *overrides], f"study.methods.{label}", shown=overrides)
    acts_alone = composed.planner.mode in PLANNERS  # a planner that chooses the action itself: no policy
    if composed.policy in (PolicyKind.brain, PolicyKind.tabular_q) and not acts_alone:
        fail(f"study.methods.{label}: policy={composed.policy} is learned: a study's brains come from its arms")
    return composed.policy, composed.planner, composed.potential_field


def arm_planners(cfg: StudyConfig) -> dict[str, object]:
    """`study.planners` composed: label -> planner config (exit 2 on a bad override)."""
    return {
        label: checked("evaluate", [GOAL_PRESET, *overrides], f"study.planners.{label}", shown=overrides).planner
        for label, overrides in cfg.study.planners.items()
    }


def evaluation_key(cfg: StudyConfig, scenario: ScenarioConfig, source: str) -> dict:
    """What an evaluation's figures depend on: reused only when all of it matches."""
    return {
        "source": source,
        "scenario": OmegaConf.to_container(OmegaConf.structured(scenario), resolve=True),
        "seeds": list(cfg.seeds),
        "num_envs": cfg.num_envs,
        "steps": cfg.steps,
        "burn_in": cfg.burn_in,
        "min_ticks": cfg.min_ticks,
    }


def evaluate_one(
    cfg, scenario, where, name, policy_factory, source, out_dir, tags, experiment_id, planner=None
) -> pd.DataFrame:
    """One method on one scenario (`where`: its label in the study) over the report seeds, as a child run;
    reused when its key matches. `policy_factory()` gives (policy, guide: a goal task's navigator or None);
    `planner(world)`: a privileged policy built on the evaluation's own worlds instead (the ceiling)."""
    import mlflow

    from qnav import tracking
    from qnav.eval import evaluate
    from qnav.eval.summary import log_evaluation

    key = evaluation_key(cfg, scenario, source)
    done = out_dir / "evaluation.json"
    if done.exists() and json.loads(done.read_text()) == key and (out_dir / "seeds.csv").exists():
        return pd.read_csv(out_dir / "seeds.csv")
    out_dir.mkdir(parents=True, exist_ok=True)
    policy, guide = (None, None) if planner else policy_factory()
    result = evaluate(
        scenario,
        policy,
        cfg.num_envs,
        cfg.steps,
        tuple(cfg.seeds),
        cfg.device,
        burn_in=cfg.burn_in,
        compile=cfg.compile_sim,
        guide=guide,
        min_ticks=cfg.min_ticks,
        progress=f"{name} on {where}" if cfg.progress else None,
        planner=planner,
    )
    label = f"eval-{name}-{where}"
    with tracking.tracked_run(run_name=label, tags=tags, experiment_id=experiment_id):
        mlflow.log_params({"seeds": list(cfg.seeds), "num_envs": cfg.num_envs, "source": source})
        log_evaluation(result, scenario, name, label, out_dir)
    done.write_text(json.dumps(key, indent=1) + "\n")
    return result.seed_table()


def evaluate_all(cfg, scenarios, methods, planners, jobs, finished, study_dir, experiment_id, parent) -> list:
    """Every brain (with its planners on goal scenarios), baseline and fixed method on every judged scenario: the
    study's `Scenario` books."""
    from qnav.baselines import make_baseline
    from qnav.eval.study import Method, Scenario
    from qnav.planning import PLANNERS, Mode, PlannerConfig, with_navigator
    from qnav.planning.chase_oracle import ChaseOracle

    books = []
    base = {"qnav.command": "evaluate", "qnav.study": cfg.study.name, "mlflow.parentRunId": parent}
    for scenario_name, scenario in scenarios.items():
        book, goal = Scenario(scenario_name), scenario.task is Task.goal
        for arm, seeds in finished.items():
            for seed, job_dir in sorted(seeds.items()):
                artifact = trained_artifact(job_dir)
                run = json.loads((job_dir / JOB_FILE).read_text())
                job = jobs[arm][seed][1]  # a goal brain reads the goal inputs it was trained with, steers its path
                judged = (
                    make_scenario(scenario, sensor={"goal_inputs": True})
                    if job.scenario.sensor.goal_inputs
                    else scenario
                )
                ways = {arm: job.planner if goal else None}
                ways |= {f"{arm}+{label}": planner for label, planner in planners.items()} if goal else {}
                for name, planner in ways.items():
                    method = book.methods.setdefault(name, Method(name, learned=True))
                    tags = base | {"qnav.arm": arm, "qnav.train_seed": str(seed), "qnav.scenario": scenario_name}
                    tags |= {"qnav.policy": name, "qnav.brain": str(artifact), "qnav.train_commit": run["commit"]}
                    out = study_dir / "eval" / scenario_name / name / f"s{seed}"
                    factory = lambda a=artifact, s=judged, p=planner: make_policy(a, s, cfg.device, p)
                    source = f"{artifact} @ {run['commit']}" + (f" with {planner}" if planner else "")
                    method.runs[seed] = evaluate_one(
                        cfg, judged, scenario_name, f"{name}-s{seed}", factory, source, out, tags, experiment_id
                    )
        fixed = {str(b): (b, PlannerConfig(), None) for b in cfg.study.baselines} | methods
        for name, (policy, planner, gains) in fixed.items():
            if planner.mode is not Mode.none and not goal:
                continue  # a path needs a goal
            tags = base | {"qnav.arm": name, "qnav.policy": name, "qnav.scenario": scenario_name}
            out = study_dir / "eval" / scenario_name / name
            acts_alone = planner.mode in PLANNERS

            def factory(policy=policy, planner=planner, gains=gains, scenario=scenario, acts_alone=acts_alone):
                return with_navigator(planner, None if acts_alone else make_baseline(policy, scenario, gains=gains))

            source = name if planner.mode is Mode.none and gains is None else f"{name}: {policy} {planner} {gains}"
            table = evaluate_one(cfg, scenario, scenario_name, name, factory, source, out, tags, experiment_id)
            privileged = planner.mode is Mode.oracle  # it plans on the simulator's state: an upper reference
            book.methods[name] = Method(name, learned=False, runs={0: table}, privileged=privileged)
        if cfg.study.ceiling and scenario.task is Task.chase:  # an upper reference: it reads the true state
            tags = base | {"qnav.arm": CEILING, "qnav.policy": CEILING, "qnav.scenario": scenario_name}
            out = study_dir / "eval" / scenario_name / CEILING
            table = evaluate_one(
                cfg, scenario, scenario_name, CEILING, None, CEILING, out, tags, experiment_id, ChaseOracle
            )
            book.methods[CEILING] = Method(CEILING, learned=False, runs={0: table}, privileged=True)
        books.append(book)
    return books


def training_curves(finished: dict) -> dict[str, list[pd.DataFrame]]:
    """Each arm's training curves (frames, wall seconds from the logged rate, the training figures)."""
    curves = {}
    for arm, seeds in finished.items():
        for job_dir in seeds.values():
            path = job_dir / "learning_curves.csv"
            if path.exists():
                frame = pd.read_csv(path)
                if "frames_per_s" in frame.columns:
                    frame["seconds"] = frame["frames"] / frame["frames_per_s"]
                    curves.setdefault(arm, []).append(frame)
    return curves


def write_report(cfg, books, finished, study_dir: Path, command: str) -> tuple[Path, str]:
    """The report folder (Markdown, CSVs, PNGs) and its Markdown."""
    from qnav.eval.study import comparisons, comparisons_markdown, learning_bands, scatter, summary, summary_markdown

    report = study_dir / "report"
    report.mkdir(exist_ok=True)
    seeds, metrics = list(cfg.seeds), list(cfg.study.metrics)
    commit, dirty = code_state()
    arms = ", ".join(f"{arm} ({len(s)} training seeds)" for arm, s in finished.items()) or "none"
    fixed = [*map(str, cfg.study.baselines), *cfg.study.methods]
    privileged = sorted({m.name for book in books for m in book.methods.values() if m.privileged})
    lines = [
        f"# Study `{cfg.study.name}`",
        "",
        f"Made by `{command}` at commit {commit[:10]}{' (uncommitted changes)' if dirty else ''}, "
        f"{time.strftime('%Y-%m-%d')}.",
        "",
        f"- Learned arms: {arms}; fixed policies: {', '.join(fixed) or 'none'}.",
        *(
            [
                "- Privileged, an upper reference and not a robot method (it plans on the simulator's true state, "
                f"every object's position and velocity): {', '.join(f'`{name}`' for name in privileged)}."
            ]
            if privileged
            else []
        ),
        f"- Judged on {cfg.seed_set} seeds {seeds}, {cfg.num_envs} worlds x {cfg.steps} ticks each "
        "(continuing scenarios: metrics.md's steady state).",
        "- ± is a 95% Student's t interval: over training seeds (each brain's mean over the evaluation seeds) for "
        "a learned arm, over evaluation seeds for a fixed policy. n is stated.",
        "- A beats B when the 95% interval of the paired difference excludes 0 (paired over training seeds when "
        "either side is learned, over evaluation seeds between two fixed policies). IQM and P(A better) come with "
        "95% stratified bootstrap intervals over training seeds (rliable's estimators).",
    ]
    summaries, compared = [], []
    for book in books:
        table = summary(book, metrics, seeds).assign(scenario=book.name)
        pairs = comparisons(book, metrics, seeds, cfg.study.reference).assign(scenario=book.name)
        summaries.append(table)
        compared.append(pairs)
        lines += ["", f"## {book.name}", "", summary_markdown(table, metrics), "", comparisons_markdown(pairs)]
    scores = pd.concat(
        [
            t.assign(scenario=b.name, method=m.name, train_seed=s if m.learned else None)
            for b in books
            for m in b.methods.values()
            for s, t in m.runs.items()
        ],
        ignore_index=True,
    )
    scores.to_csv(report / "scores.csv", index=False)
    pd.concat(summaries, ignore_index=True).to_csv(report / "summary.csv", index=False)
    pd.concat(compared, ignore_index=True).to_csv(report / "comparisons.csv", index=False)
    pictures = [scatter(books, seeds, report / "reward_vs_contacts.png")]
    curves = training_curves(finished)
    if curves:
        pictures.append(learning_bands(curves, report / "learning_curves.png"))
    lines += ["", "## Pictures", ""] + [f"![{p.stem}]({p.name})" for p in pictures]
    markdown = "\n".join(lines) + "\n"
    (report / "report.md").write_text(markdown)
    return report, markdown


def open_parent(cfg: StudyConfig, uri: str, experiment_id: str, study_dir: Path) -> str:
    """The study's parent run: the one an earlier `qnav study` of this folder made (resumed), or a new one."""
    from mlflow import MlflowClient

    client = MlflowClient(uri)
    where = str(study_dir.resolve())
    found = client.search_runs(
        [experiment_id], f"tags.`qnav.command` = 'study' and tags.`qnav.study_dir` = '{where}'", max_results=1
    )
    if found:
        client.update_run(found[0].info.run_id, status="RUNNING")
        return found[0].info.run_id
    spec = OmegaConf.to_container(OmegaConf.structured(cfg.study), resolve=True)
    run = client.create_run(
        experiment_id,
        run_name=f"study-{cfg.study.name}",
        tags={"qnav.command": "study", "qnav.study": cfg.study.name, "qnav.study_dir": where},
    )
    for key, value in spec.items():
        client.log_param(run.info.run_id, f"study.{key}", json.dumps(value)[:6000])
    client.log_param(run.info.run_id, "seeds", json.dumps(list(cfg.seeds)))
    return run.info.run_id


@hydra_app("study")
def main(cfg: StudyConfig) -> None:
    import torch
    from mlflow import MlflowClient

    from qnav import tracking
    from qnav.cli.app import run_dir

    torch.set_num_threads(cfg.threads)
    jobs = arm_jobs(cfg)
    scenarios = judged_scenarios(cfg, jobs)
    methods = {label: fixed_method(label, overrides) for label, overrides in cfg.study.methods.items()}
    planners = arm_planners(cfg)
    study_dir = run_dir()
    command = " ".join(["qnav study", *sys.argv[1:]])
    uri = cfg.tracking.tracking_uri or tracking.default_tracking_uri()
    experiment = cfg.tracking.experiment or f"qnav-study-{cfg.study.name}"
    experiment_id = tracking.setup_experiment(uri, experiment)
    parent = open_parent(cfg, uri, experiment_id, study_dir)
    client, status = MlflowClient(uri), "FAILED"
    try:
        trained_in = study_dir.parent / cfg.study.trained_in if cfg.study.trained_in else study_dir
        finished = train_arms(cfg, jobs, trained_in / "train", uri, experiment, parent)
        books = evaluate_all(cfg, scenarios, methods, planners, jobs, finished, study_dir, experiment_id, parent)
        report, markdown = write_report(cfg, books, finished, study_dir, command)
        client.log_artifacts(parent, str(report), artifact_path="report")
        if cfg.output:
            shutil.copytree(report, cfg.output, dirs_exist_ok=True)
        print(markdown)
        print(f"qnav: study {cfg.study.name}: parent run {parent}, report in {report}")
        status = "FINISHED"
    finally:
        client.set_terminated(parent, status)

"""`qnav study` and its statistics: paired differences, the IQM's stratified bootstrap, the probability of
improvement, and a whole study (train, reuse, evaluate on report seeds, report, MLflow tree)."""

import json
from pathlib import Path

import mlflow
import numpy as np
import pandas as pd
import pytest
from helpers.cli import TINY, Qnav
from scipy import stats as scipy_stats

from qnav import tracking
from qnav.cli.schema import CONF_DIR
from qnav.eval import stats
from qnav.eval.study import Method, Scenario, comparisons, pairs

# the shared tiny run, its worlds stepped in this process: the launcher tests start collector processes
STUDY_TINY = [TINY, "collector.workers=0"]


def test_t_interval_matches_scipy():
    values = [0.1, 0.4, 0.35, 0.2]
    mean, half, n = stats.t_interval(values)
    low, high = scipy_stats.t.interval(0.95, 3, loc=np.mean(values), scale=scipy_stats.sem(values))
    assert (n, mean) == (4, pytest.approx(0.2625)) and half == pytest.approx((high - low) / 2)
    assert stats.format_interval(*stats.t_interval([0.5])) == "0.5 (n = 1)"  # never "± nan"


def test_paired_difference_units_and_verdicts():
    learned = np.array([[3.0, 3.2, 2.8], [2.9, 3.1, 3.0], [3.3, 3.0, 3.1]])  # 3 training seeds x 3 eval seeds
    fixed = np.array([[1.0, 2.0, 1.5]])
    reward = stats.paired_difference("reward_per_step", "dqn", learned, "pf", fixed)
    assert (reward.n, reward.over) == (3, "training seeds")
    assert reward.mean == pytest.approx(learned.mean() - fixed.mean()) and reward.verdict == "dqn beats pf"
    contacts = stats.paired_difference("contacts_per_1k", "dqn", learned, "pf", fixed)
    assert contacts.verdict == "pf beats dqn"  # fewer contacts is better
    noisy = stats.paired_difference("reward_per_step", "a", np.array([[1.0], [0.0]]), "b", np.array([[0.5], [0.5]]))
    assert noisy.verdict == "no difference shown"
    two_fixed = stats.paired_difference("reward_per_step", "x", fixed, "y", fixed - 0.1)
    assert (two_fixed.n, two_fixed.over) == (3, "evaluation seeds")
    with pytest.raises(ValueError, match="same seeds"):
        stats.paired_difference("reward_per_step", "a", learned, "b", fixed[:, :2])
    with pytest.raises(ValueError, match="matched"):
        stats.paired_difference("reward_per_step", "a", learned, "b", learned[:2])


def test_iqm_bootstrap_and_probability_of_improvement():
    scores = np.arange(12, dtype=float).reshape(4, 3)
    assert stats.iqm(scores) == pytest.approx(np.mean(np.arange(3, 9)))  # the middle half of 0..11
    value, low, high = stats.stratified_bootstrap(stats.iqm, scores, reps=500)
    assert value == pytest.approx(5.5) and low < value < high
    assert stats.stratified_bootstrap(stats.iqm, scores, reps=500) == (value, low, high)  # seeded
    better, worse = scores + 100, scores
    assert stats.probability_of_improvement(better, worse) == 1.0
    assert stats.probability_of_improvement(better, worse, lower_is_better=True) == 0.0
    assert stats.probability_of_improvement(scores, scores) == pytest.approx(0.5)
    # a stack of matrices (the bootstrap's resamples) gives each one's statistic, as one at a time would
    rng = np.random.default_rng(0)
    stack_a, stack_b = rng.normal(size=(6, 3, 5)), rng.integers(0, 2, size=(6, 2, 5)).astype(float)
    assert np.array_equal(stats.iqm(stack_a), [stats.iqm(m) for m in stack_a])
    for lower in (False, True):
        one_by_one = [stats.probability_of_improvement(a, b, lower) for a, b in zip(stack_a, stack_b, strict=True)]
        assert np.array_equal(stats.probability_of_improvement(stack_a, stack_b, lower), one_by_one)


def book():
    seeds = [1000, 1001, 1002]

    def table(values):
        return pd.DataFrame({"seed": seeds, "reward_per_step": values, "contacts_per_1k": [1.0, 1.0, 1.0]})

    learned = Method("dqn", True, {0: table([0.03, 0.031, 0.029]), 1: table([0.028, 0.03, 0.03])})
    other = Method("dqn_small", True, {0: table([0.01, 0.012, 0.011]), 1: table([0.02, 0.01, 0.015])})
    fixed = Method("random", False, {0: table([-0.005, -0.004, -0.006])})
    return Scenario("dynamic", {"dqn": learned, "dqn_small": other, "random": fixed}), seeds


def test_comparisons_pair_the_reference_with_everything_and_each_arm_with_the_baselines():
    scenario, seeds = book()
    assert pairs(scenario, "dqn") == [("dqn", "dqn_small"), ("dqn", "random"), ("dqn_small", "random")]
    table = comparisons(scenario, ["reward_per_step"], seeds, "dqn", reps=200).set_index(["a", "b"])
    assert table.loc[("dqn", "random"), "verdict"] == "dqn beats random"
    assert table.loc[("dqn", "random"), "p_improvement"] == 1.0
    assert table.loc[("dqn", "dqn_small"), "n"] == 2 and table.loc[("dqn", "random"), "paired_over"] == "training seeds"


def run_study(tmp_path, *overrides, check=True, folder="study"):
    """A tiny `qnav study` run from `tmp_path`, into its store there (tests/helpers/cli.py)."""
    tmp_path.mkdir(parents=True, exist_ok=True)
    qnav = Qnav(tmp_path)
    result = qnav(
        "study",
        "study=two_recipes",
        "study.name=tiny",
        "study.train=[" + ",".join(f"'{o}'" for o in STUDY_TINY) + "]",
        "~study.arms.b",  # one learned arm, a: the defaults
        "study.baselines=[random]",
        "study.ceiling=false",  # the privileged planner's eager ticks would cost a minute: test_chase_oracle.py
        "study.train_seeds=[0,1]",
        "seeds=[1000,1001]",
        "num_envs=4",
        "steps=60",
        "compile_sim=false",
        "progress=false",
        f"tracking.tracking_uri={qnav.store}",
        f"hydra.run.dir={tmp_path / folder}",
        *overrides,
        timeout=900,
    )
    assert not check or result.returncode == 0, result.stderr[-3000:]
    return result


@pytest.mark.subprocess  # qnav study
def test_a_study_trains_evaluates_reports_and_reuses_its_runs(tmp_path):
    first = run_study(tmp_path)
    report = tmp_path / "study" / "report"
    markdown = (report / "report.md").read_text()
    assert "## dynamic" in markdown and "a vs random" in markdown and "report seeds [1000, 1001]" in markdown
    assert "privileged" not in markdown  # study.ceiling=false: no oracle row, and no word of one
    scores = pd.read_csv(report / "scores.csv")
    seeds = scores.groupby("method")["seed"].apply(sorted).map(tuple).to_dict()
    assert seeds == {"a": (1000, 1000, 1001, 1001), "random": (1000, 1001)}  # 2 brains x 2 seeds; 1 policy
    compared = pd.read_csv(report / "comparisons.csv")
    assert set(compared["verdict"]) <= {"a beats random", "random beats a", "no difference shown"}
    assert (report / "reward_vs_contacts.png").exists() and (report / "learning_curves.png").exists()
    assert "train: " not in first.stderr  # progress=false reaches the training jobs: no bar fills the log

    mlflow.set_tracking_uri(f"sqlite:///{tmp_path / 'mlflow.db'}")
    runs = mlflow.search_runs(experiment_names=["qnav-study-tiny"])
    parent = runs[runs["tags.qnav.command"] == "study"]
    assert len(parent) == 1 and parent["status"].item() == "FINISHED"
    parent_id = parent["run_id"].item()
    evaluations = runs[runs["tags.qnav.study"].eq("tiny") & runs["tags.qnav.command"].eq("evaluate")]
    assert len(evaluations) == 3 and (evaluations["tags.mlflow.parentRunId"] == parent_id).all()
    arm = runs[runs["tags.qnav.command"] == "sweep"]
    assert (arm["tags.mlflow.parentRunId"] == parent_id).all()
    trained = runs[runs["tags.qnav.command"] == "train"]
    assert len(trained) == 2 and set(trained["tags.mlflow.parentRunId"]) == set(arm["run_id"])

    again = run_study(tmp_path)  # the same config and commit: nothing is trained or evaluated again
    assert again.stdout.count(": reused") == 2 and "qnav: training" not in again.stdout, first.stdout[-2000:]
    rerun = mlflow.search_runs(experiment_names=["qnav-study-tiny"])
    assert sorted(rerun["run_id"]) == sorted(runs["run_id"])  # the same parent run, no new one
    assert (rerun[rerun["tags.qnav.command"] == "study"]["status"] == "FINISHED").all()

    # another study of the same arms, judged on a variant too: it trains nothing (study.trained_in)
    crowded = "+study.variants.crowded=['scenario.n_obstacles=50']"
    shared = run_study(tmp_path, "study.name=elsewhere", f"study.trained_in={tmp_path / 'study'}", crowded, folder="o")
    assert shared.stdout.count(": reused") == 2 and "qnav: training" not in shared.stdout, shared.stdout[-2000:]
    scores = pd.read_csv(tmp_path / "o" / "report" / "scores.csv")
    contacts = scores[scores["method"] == "random"].groupby("scenario")["contacts_per_1k"].mean()
    assert contacts["crowded"] > contacts["dynamic"]  # random walks into 50 obstacles more often than into 25
    assert "## crowded" in (tmp_path / "o" / "report" / "report.md").read_text()

    # the goal task: fixed methods as `qnav evaluate` overrides (a planner, a baseline on the path, the oracle) and
    # the arm's brains with a path too; a planner's method is left out where there is no goal
    goal = [
        "study.name=goal",
        f"study.trained_in={tmp_path / 'study'}",
        "study.scenarios=[office_goal_static,dynamic]",
        "study.metrics=[success_rate,collision_rate,reward_per_step]",
        "+study.methods.astar_dwa=['planner.mode=dwa']",  # a key on the command line takes no +; in a file it may
        "+study.methods.pf_waypoint=['policy=potential_field','planner.mode=waypoint']",
        "+study.methods.oracle=['planner.mode=oracle']",
        "+study.planners.waypoint=['planner.mode=waypoint']",
    ]
    judged = run_study(tmp_path, *goal, folder="g")
    assert "qnav: training" not in judged.stdout, judged.stdout[-2000:]
    scores = pd.read_csv(tmp_path / "g" / "report" / "scores.csv")
    methods = scores.groupby("scenario")["method"].unique().map(set).to_dict()
    fixed = {"random", "astar_dwa", "pf_waypoint", "oracle"}
    assert methods == {"office_goal_static": {"a", "a+waypoint", *fixed}, "dynamic": {"a", "random"}}
    success = scores[scores["scenario"] == "office_goal_static"].groupby("method")["success_rate"].mean()
    assert success["oracle"] > success["random"] and success["a+waypoint"] >= 0
    markdown = (tmp_path / "g" / "report" / "report.md").read_text()
    assert "Privileged, an upper reference" in markdown and "`oracle`" in markdown


@pytest.mark.subprocess  # qnav study
@pytest.mark.parametrize(
    ("override", "says"),
    [
        ("study.arms.a=['algo.lrr=1']", "study.arms.a: debug=tiny collector.workers=0 algo.lrr=1: Could not override"),
        ("+study.variants.x=['algo.lr=1']", "study.variants.x: ['algo.lr=1'] are not scenario overrides"),
        ("+study.variants.x=['scenario.n_obstacles=-1']", "study.variants.x: scenario.n_obstacles=-1: n_obstacles"),
        ("+study.methods.x=['algo.lr=1']", "study.methods.x: ['algo.lr=1'] are not policy or planner or potential"),
        ("+study.methods.x=['planner.mode=fly']", "study.methods.x: planner.mode=fly:"),
        ("+study.methods.x=['policy=brain']", "study.methods.x: policy=brain is learned"),
        ("+study.methods.random=['planner.mode=dwa']", "study: ['random'] name more than one"),
    ],
)
def test_a_bad_arm_or_variant_stops_the_study_before_anything_exists(tmp_path, override, says):
    result = run_study(tmp_path, override, check=False)
    assert result.returncode == 2 and says in result.stderr, result.stderr
    assert "Traceback" not in result.stderr
    assert not (tmp_path / "study").exists() and not (tmp_path / "mlflow.db").exists()


def test_a_killed_job_is_resumed_a_finished_one_reused_and_another_config_moved_aside(tmp_path):
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from qnav.cli import schema
    from qnav.cli.study import JOB_FILE, job_state

    schema.register("study")
    with initialize_config_dir(config_dir=schema.CONF_DIR, version_base="1.3"):
        job, other, quiet = (
            OmegaConf.to_object(compose("train", overrides=overrides))
            for overrides in (["seed=3"], ["seed=4"], ["seed=3", "progress=false"])
        )
    job_dir = tmp_path / "s3"
    assert job_state(job_dir, job, "abc", retrain=False) == "new"
    job_dir.mkdir()
    OmegaConf.save(OmegaConf.structured(job), job_dir / "config.yaml")
    (job_dir / "checkpoint.pt").write_bytes(b"")
    assert job_state(job_dir, job, "abc", retrain=False) == "resume"  # killed after a checkpoint, before the end
    assert job_state(job_dir, other, "abc", retrain=False) == "stale"  # another config was trained there
    (job_dir / JOB_FILE).write_text('{"commit": "abc"}')
    assert job_state(job_dir, job, "abc", retrain=False) == "done"
    assert job_state(job_dir, quiet, "abc", retrain=False) == "done"  # a progress bar is not part of the recipe
    assert job_state(job_dir, job, "def", retrain=False) == "stale"  # the same config at another commit
    version = tracking.code_version()  # ... unless that commit changed no code (docs only), trained clean
    (job_dir / JOB_FILE).write_text(json.dumps({"commit": "abc", "code": version, "dirty": False}))
    assert job_state(job_dir, job, "def", retrain=False) == "done"
    (job_dir / JOB_FILE).write_text(json.dumps({"commit": "abc", "code": version, "dirty": True}))
    assert job_state(job_dir, job, "def", retrain=False) == "stale"
    assert job_state(job_dir, job, "abc", retrain=True) == "stale"


@pytest.mark.heavy  # composes every job of every study: seconds each
@pytest.mark.parametrize("name", sorted(path.stem for path in (Path(CONF_DIR) / "study").glob("*.yaml")))
def test_every_shipped_study_composes_its_arms_scenarios_and_methods(name):
    """What `qnav study study=<name>` checks before anything runs, for each study `make results` may run."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from qnav.cli import schema
    from qnav.cli.study import arm_jobs, arm_planners, fixed_method, judged_scenarios

    schema.register("study")
    with initialize_config_dir(config_dir=schema.CONF_DIR, version_base="1.3"):
        cfg = OmegaConf.to_object(compose("study", overrides=[f"study={name}"]))
        jobs = arm_jobs(cfg)
        scenarios = judged_scenarios(cfg, jobs)
        methods = {label: fixed_method(label, overrides) for label, overrides in cfg.study.methods.items()}
        planners = arm_planners(cfg)
    assert cfg.study.name == name and scenarios
    assert all(sorted(seeds) == sorted(cfg.study.train_seeds) for seeds in jobs.values())
    assert methods.keys() == cfg.study.methods.keys() and planners.keys() == cfg.study.planners.keys()

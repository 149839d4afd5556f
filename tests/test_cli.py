"""The `qnav` command end to end with tiny budgets, writing into tmp_path."""

import subprocess
from pathlib import Path

import pytest

from qnav.agents import NetworkConfig, QNetwork, save_brain
from qnav.cli import main, schema
from qnav.sim import make_scenario


def test_demo_writes_a_picture_and_a_gif(tmp_path):
    main(["demo", "steps=12", "num_worlds=2", f"hydra.run.dir={tmp_path}"])
    assert (tmp_path / "demo.png").stat().st_size > 1000
    assert (tmp_path / "demo.gif").stat().st_size > 1000
    assert (tmp_path / ".hydra" / "config.yaml").exists()


def test_demo_drives_with_a_brain_and_refuses_one_that_does_not_fit(tmp_path, capsys, run_qnav):
    network = QNetwork(NetworkConfig(hidden=[8]), 152)
    save_brain(tmp_path / "brain", network, make_scenario("dynamic"))
    main(["demo", "steps=6", "num_worlds=2", f"brain={tmp_path / 'brain'}", f"hydra.run.dir={tmp_path / 'run'}"])
    assert (tmp_path / "run" / "demo.gif").exists() and f"(brain {tmp_path / 'brain'})" in capsys.readouterr().out
    rays = ["scenario.sensor.n_rays=12", f"hydra.run.dir={tmp_path / 'bad'}"]
    result = run_qnav("demo", f"brain={tmp_path / 'brain'}", *rays)
    assert result.returncode == 2 and "does not match scenario" in result.stderr and not (tmp_path / "bad").exists()


@pytest.mark.heavy
def test_bench_prints_a_table(tmp_path, capsys):
    main(
        [
            "bench",
            "scenarios=[dynamic]",
            "batch_sizes=[1,8]",
            "max_steps=20",
            "repeats=1",
            "compile=false",
            f"hydra.run.dir={tmp_path}",
        ]
    )
    out = capsys.readouterr().out
    one = next(line for line in out.splitlines() if line.startswith("| dynamic | 1 |"))
    assert one.endswith(" s) |") and one.count("|") == 7  # the single-robot Gymnasium env too, with its start
    assert "| dynamic | 8 |" in out
    assert "| dynamic | 8 |" in (tmp_path / "BENCHMARKS.sim.md").read_text()


def test_a_typo_in_an_override_fails_clearly(tmp_path, run_qnav):
    result = run_qnav("demo", "scenario.n_obstacle=3", f"hydra.run.dir={tmp_path}")
    assert result.returncode != 0 and "n_obstacle" in result.stderr
    assert not (tmp_path / "demo.png").exists()


def test_a_negative_count_fails_naming_the_field(tmp_path, run_qnav):
    result = run_qnav("demo", "scenario.n_obstacles=-2", f"hydra.run.dir={tmp_path}")
    assert result.returncode == 2 and "n_obstacles: must be >= 0" in result.stderr


def test_unknown_command_and_help(run_qnav):
    assert run_qnav("fly").returncode == 2
    result = run_qnav("--help")
    assert result.returncode == 0 and "demo" in result.stdout


@pytest.mark.parametrize("command", ["train", "evaluate", "compare", "tune", "demo", "report", "bench", "ui", "export"])
def test_command_help_says_what_it_does_with_examples_and_each_fields_comment(command, capsys):
    with pytest.raises(SystemExit) as end:
        main([command, "--help"])
    out = capsys.readouterr().out
    assert end.value.code == 0 and out.startswith(f"qnav {command}: ") and "Examples:\n  qnav " in out
    if command == "train":  # the value as composed (overrides too) and the schema's comment
        assert "algo.replay_capacity = 200000" in out and "# replay memory D, transitions" in out
        experiments = sorted(p.stem for p in (Path(schema.CONF_DIR) / "experiment").glob("*.yaml"))
        assert f"experiment: {', '.join(experiments)}" in out and "paper_dynamic" in experiments
        assert "reward: paper, safety, sparse" in out  # a group whose default is null is listed too
        assert "recipe: dqn/stationary, dqn/waterworld" in out  # an optional one too, its options in folders
    if command == "evaluate":
        assert "explore = 0.0" in out and "# epsilon while evaluating a brain" in out


def test_help_shows_the_overridden_config(run_qnav):
    result = run_qnav("train", "scenario=stationary", "algo.gamma=0.9", "--help")
    assert result.returncode == 0 and "scenario.name = stationary" in result.stdout
    assert "algo.gamma = 0.9 " in result.stdout


@pytest.mark.parametrize("scenario", ["stationary", "waterworld"])
def test_scenario_and_reward_groups_compose(tmp_path, scenario):
    main(["demo", f"scenario={scenario}", "reward=sparse", "steps=3", "num_worlds=1", f"hydra.run.dir={tmp_path}"])
    config = (tmp_path / ".hydra" / "config.yaml").read_text()
    assert f"name: {scenario}" in config and "safety_penalty: 0.0" in config


def test_two_commands_started_together_get_run_dirs_of_their_own(tmp_path, run_qnav):
    started = [run_qnav.start("demo", "steps=1", "num_worlds=1", stdout=subprocess.DEVNULL) for _ in range(2)]
    assert all(p.wait(timeout=300) == 0 for p in started)
    runs = list((tmp_path / "outputs" / "demo").iterdir())
    assert len(runs) == 2 and all((run / "demo.gif").exists() for run in runs)  # same second, separate folders

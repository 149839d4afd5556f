"""Configs: every option of every config group composes into a valid, typed config (Hydra's compose API), the
scenario group is qnav.sim's presets, and values no world can have fail at once, naming the field."""

from dataclasses import replace
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

from qnav.agents.config import ShapingConfig
from qnav.cli import help as command_help
from qnav.cli import schema
from qnav.sim import PRESETS, ConfigError, World, make_scenario

CONF = Path(schema.CONF_DIR)
GROUPS = ["recipe", "shaping", "reward", "network", "epsilon", "algo", "collector", "tracking", "experiment", "debug"]
OPTIONS = [("scenario", name) for name in PRESETS] + [
    (g, p.relative_to(CONF / g).with_suffix("").as_posix()) for g in GROUPS for p in sorted((CONF / g).rglob("*.yaml"))
]


@pytest.fixture(scope="module", autouse=True)
def registered():
    schema.register()


def make(*overrides, name="train"):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return OmegaConf.to_object(compose(config_name=name, overrides=list(overrides)))


@pytest.mark.parametrize(("group", "option"), OPTIONS)
def test_every_group_option_composes(group, option):
    cfg = make(f"{group}={option}")
    assert isinstance(cfg, schema.TrainConfig)


def test_defaults_and_overrides_reach_the_dataclasses():
    cfg = make("scenario.n_obstacles=40", "network=mlp", "network.hidden=[64,32]", "epsilon=exponential")
    assert cfg.scenario.n_obstacles == 40 and cfg.scenario.total_objects == 65
    assert cfg.network.hidden == [64, 32] and cfg.epsilon.value(0) == 1.0
    assert cfg.scenario.reward.safety_penalty == 0.1  # the dynamic preset's own reward


def test_paper_experiments_use_the_papers_settings():
    cfg = make("experiment=paper_dynamic")
    assert cfg.scenario.name == "dynamic" and cfg.network.name == "paper" and cfg.network.output == "sigmoid"
    assert (cfg.algo.gamma, cfg.algo.lr, cfg.algo.optimizer, cfg.epsilon.start) == (0.9, 0.005, "sgd", 0.2)
    assert make("experiment=paper_stationary").scenario.n_obstacles == 30


def test_the_goal_local_experiment_trains_on_waypoints_with_the_goal_inputs():
    cfg = make("experiment=goal_local")
    assert cfg.scenario.name == "office_goal_dynamic" and cfg.scenario.sensor.obs_dim == 155
    assert cfg.planner.mode == "waypoint" and cfg.eval.scenarios == ["office_goal_static", "office_goal_dynamic"]
    still = make("experiment=goal_local", "scenario=office_goal_static")
    assert still.scenario.object_speed == 0 and still.scenario.sensor.goal_inputs  # the experiment's settings stay


def test_reward_group_replaces_the_scenarios_reward():
    assert make("scenario=waterworld").scenario.reward.safety_penalty == 0.0
    assert make("scenario=waterworld", "reward=paper").scenario.reward.safety_penalty == 0.1
    assert make("reward=safety").scenario.reward.safety_penalty == 0.5


@pytest.mark.parametrize("name", ["demo", "bench"])
def test_other_primary_configs_compose(name):
    assert make(name=name) is not None


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_the_scenario_group_is_the_python_presets(preset):
    """`scenario=<name>` composes qnav.sim's preset, field for field: there is no second copy to drift."""
    assert make(f"scenario={preset}").scenario == PRESETS[preset] == make_scenario(preset)
    assert not (CONF / "scenario").exists()  # the presets are set in qnav/sim/config.py only


def test_a_preset_field_is_an_override():
    cfg = make("scenario=stationary", "scenario.n_obstacles=40", "scenario.sensor.n_rays=16")
    assert (cfg.scenario.n_obstacles, cfg.scenario.n_targets, cfg.scenario.sensor.obs_dim) == (40, 30, 82)
    assert PRESETS["stationary"].n_obstacles == 30  # composing copies the preset
    with pytest.raises(ConfigCompositionException, match="n_obstacle"):
        make("scenario.n_obstacle=3")


@pytest.mark.heavy
def test_help_lists_every_option_of_the_groups():
    shown = command_help.show("train", "train a DQN", [])
    assert f"  scenario: {', '.join(sorted(PRESETS))}\n" in shown and "schema" not in shown
    assert "  recipe: dqn/stationary, dqn/waterworld\n" in shown and "  debug: tiny\n" in shown


@pytest.mark.heavy
def test_training_shapes_the_safety_penalty_and_the_paper_does_not():
    cfg = make()
    assert cfg.shaping.apply(cfg.scenario).reward.safety_penalty == pytest.approx(0.3)
    assert cfg.scenario.reward.safety_penalty == 0.1  # what the final evaluation and reports score
    paper = make("experiment=paper_dynamic")
    assert paper.shaping.apply(paper.scenario) is paper.scenario
    water = make("experiment=waterworld")
    assert water.shaping.apply(water.scenario).reward.safety_penalty == 0.0
    harsher = make("shaping.obstacle_scale=4", "shaping.wall_step=0.2", "shaping.idle_step=0.05")
    trained_on, evaluated_on = harsher.shaping.apply(harsher.scenario).reward, harsher.scenario.reward
    assert (trained_on.obstacle, trained_on.wall, trained_on.idle) == (-4, -0.2, -0.05)
    assert (evaluated_on.obstacle, evaluated_on.wall, evaluated_on.idle) == (-1, 0, 0)
    stepped = make("shaping.safety_step=0.05")
    assert (
        stepped.shaping.apply(stepped.scenario).reward.safety_step == 0.05 and stepped.scenario.reward.safety_step == 0
    )


@pytest.mark.heavy
def test_a_presets_recipe_is_one_file_that_its_algorithm_and_scenario_pick():

    defaults = make()
    assert defaults.shaping == ShapingConfig(safety_scale=3.0)  # train.yaml's, for a scenario without a recipe
    for preset in ("stationary", "waterworld"):  # conf/recipe/dqn/<preset>.yaml: all that differs from the defaults
        recipe, cfg = OmegaConf.load(CONF / "recipe" / "dqn" / f"{preset}.yaml"), make(f"scenario={preset}")
        assert all(getattr(cfg.algo, k) == v != getattr(defaults.algo, k) for k, v in recipe.algo.items())
        assert cfg.shaping == (ShapingConfig(**recipe.shaping) if "shaping" in recipe else defaults.shaping)
        assert make(f"scenario={preset}", "~recipe").algo == defaults.algo  # `~recipe`: the defaults alone
    stationary = make("scenario=stationary")
    assert stationary.shaping != defaults.shaping and make("experiment=waterworld") == make("scenario=waterworld")
    assert make("scenario=stationary", "shaping.idle_step=0").shaping == replace(stationary.shaping, idle_step=0)
    assert make("scenario=stationary", "algo.loss=smooth_l1").algo.loss == "smooth_l1"  # overrides win
    unshaped = make("scenario=stationary", "shaping=none")  # shaping is shaping only: the recipe's algo stays
    assert unshaped.shaping == ShapingConfig() and unshaped.algo == stationary.algo
    # another algorithm keeps its own budget and loss on the preset: the Q-table, the paper's DQN
    assert make("algo=tabular_q", "scenario=stationary").algo == make("algo=tabular_q").algo
    assert make("algo=tabular_q", "scenario=stationary").shaping == defaults.shaping
    assert make("algo=paper", "scenario=stationary").algo == make("algo=paper").algo
    assert all(make(f"experiment={e}").shaping == ShapingConfig() for e in ("paper_stationary", "goal_local"))
    assert make("experiment=paper_stationary").algo == make("experiment=paper_dynamic").algo  # the paper's own


def test_search_spaces_and_report_baselines_are_choices():
    space = make("space=dqn_dynamic", name="tune").space
    assert {r.type for r in space.params.values()} == set(schema.ParamKind)
    with pytest.raises(schema.ConfigError, match=r"type: unknown type 'flaot' \(choose from float, int, categorical\)"):
        schema.ParamRange(type="flaot", low=0, high=1)
    assert make(name="report").baselines == list(schema.Baseline)
    assert make("baselines=[potential_field]", name="report").baselines == [schema.Baseline.potential_field]


@pytest.mark.parametrize(
    ("name", "overrides"),
    [("dynamic", []), ("stationary", ["scenario=stationary"]), ("waterworld", ["experiment=waterworld"])],
)
def test_each_shipped_brain_was_trained_with_what_its_preset_trains_with_today(name, overrides):
    """`make brains` retrains them (seed 0): a default changed without a new brain shows up here."""
    from qnav.agents.brain import load_brain
    from qnav.tracking import flatten

    config = load_brain(f"pretrained:{name}").spec["provenance"]["config"]
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        composed = OmegaConf.to_container(compose(config_name="train", overrides=overrides), enum_to_str=True)
    assert config["seed"] == 0
    sections = ("scenario", "network", "epsilon", "algo", "shaping", "collector")
    shipped, today = (flatten({k: c[k] for k in sections}) for c in (config, composed))
    # fields added after the brain was trained are absent from its record; they default to what it had then
    changed = {k: (v, today[k]) for k, v in shipped.items() if v != today.get(k, v)}
    assert not changed, f"(shipped, today): {changed}"


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"n_obstacles": -1}, "n_obstacles"),
        ({"n_targets": -3}, "n_targets"),
        ({"n_objects": -1, "n_targets": None, "n_obstacles": None}, "n_objects"),
        ({"n_targets": 600, "n_obstacles": 600}, "n_targets + n_obstacles"),
        ({"sensor": {"max_range": 0.0}}, "sensor.max_range"),
        ({"sensor": {"n_rays": 0}}, "sensor.n_rays"),
        ({"layout": "custom", "walls": [[10, 10, 900, 10]]}, "walls[0]"),
        ({"layout": "custom", "walls": [[10, 10, 10, 10]]}, "walls[0]"),
        ({"layout": "custom", "walls": []}, "walls"),
        ({"damping": 1.0}, "damping"),
        ({"object_speed": -1.0}, "object_speed"),
        ({"robot_start": [900.0, 10.0]}, "robot_start"),
        ({"max_steps": 0}, "max_steps"),
        ({"reward": {"safety_penalty": -1.0}}, "reward.safety_penalty"),
        ({"layout": "ofice"}, "layout"),
    ],
)
def test_bad_values_name_the_field(overrides, field):
    with pytest.raises((ConfigError, ValueError)) as error:
        make_scenario("dynamic", **overrides)
    assert field in str(error.value) or (field == "layout" and "ofice" in str(error.value))


def test_unknown_field_and_preset():
    with pytest.raises(ConfigError, match="n_obstacle: unknown field"):
        make_scenario("dynamic", n_obstacle=3)
    with pytest.raises(ConfigError, match="unknown preset 'dynamc'"):
        make_scenario("dynamc")


def test_num_worlds_must_be_positive():
    with pytest.raises(ConfigError, match="num_worlds"):
        World(make_scenario("dynamic"), 0)


def test_presets_are_as_world_md_says():
    stationary, dynamic = make_scenario("stationary"), make_scenario("dynamic")
    assert (stationary.n_targets, stationary.n_obstacles, stationary.object_speed) == (30, 30, 0.0)
    assert (dynamic.n_targets, dynamic.n_obstacles, dynamic.object_speed) == (25, 25, 2.5)
    for c in (stationary, dynamic):
        assert (c.layout.value, c.obstacle_contact.value, c.respawn.value, c.max_steps) == (
            "office",
            "terminate",
            "immediate",
            1000,
        )
        assert (c.sensor.n_rays, c.sensor.max_range, c.sensor.circle_range.value, c.sensor.normalize_velocity) == (
            30,
            120,
            "surface",
            True,
        )
        assert c.sensor.obs_dim == 152 and c.safety_distance == 15

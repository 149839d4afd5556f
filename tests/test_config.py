"""Values no world can have fail at once, naming the field."""

import pytest

from qnav.sim import ConfigError, World, make_scenario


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

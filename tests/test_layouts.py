"""Layouts as data (docs/world.md, Layouts): the presets, the procedural floor plan, spawning on the reachable grid,
worlds of any size, integer coordinates from the command line, and the demo's picture of any layout."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from PIL import Image

from qnav.cli import schema
from qnav.envs.render import PATH, RAY, ray_hits, render_world
from qnav.sim import ConfigError, World, make_scenario
from qnav.sim.layouts import Layout, grid_of, largest_region, near, object_capacity, wall_segments
from qnav.sim.spawn import FreeSpace

SEGMENT_LAYOUTS = ["corridor", "open_plan", "warehouse", "procedural"]


def blocked_at(config, points: torch.Tensor) -> torch.Tensor:
    """Whether each point (..., 2) lies on a cell the layout's grid marks as unreachable."""
    grid = grid_of(config)
    rows, cols = grid.blocked.shape
    row = (points[..., 1] / grid.cell).long().clamp(0, rows - 1)
    col = (points[..., 0] / grid.cell).long().clamp(0, cols - 1)
    return grid.blocked[row, col]


@pytest.mark.parametrize("layout", SEGMENT_LAYOUTS)
def test_each_layout_holds_the_default_objects_inside_the_world(layout):
    config = make_scenario("dynamic", layout=layout)
    segments = torch.tensor(wall_segments(config))
    assert segments[:4].tolist() == [[0, 0, 700, 0], [700, 0, 700, 500], [700, 500, 0, 500], [0, 500, 0, 0]]
    assert len(segments) > 4 and (segments[:, 0::2] <= 700).all() and (segments[:, 1::2] <= 500).all()
    assert (segments >= 0).all() and ((segments[:, 2:] - segments[:, :2]).abs().sum(-1) > 0).all()
    assert object_capacity(config) >= 50
    world = World(config, 4, seed=0)
    assert world.obs.shape == (4, 152) and not blocked_at(config, world.obj_pos).any()


def test_the_procedural_plan_is_one_world_per_seed():
    plans = [wall_segments(make_scenario("dynamic", layout="procedural", layout_seed=s)) for s in (0, 0, 1)]
    assert plans[0] == plans[1] and plans[0] != plans[2]
    wider = make_scenario("dynamic", layout="procedural", layout_seed=0, floorplan={"door_width": 70})
    assert wall_segments(wider) != plans[0]


@pytest.mark.parametrize("seed", range(6))
def test_every_free_cell_of_a_procedural_plan_is_reachable(seed):
    for clutter in (0, 6):
        config = make_scenario(
            "dynamic", layout="procedural", layout_seed=seed, width=900, height=700, floorplan={"clutter": clutter}
        )
        grid = grid_of(config)
        robot_space = ~near(grid.walls, config.robot_radius / grid.cell + 0.5)
        closed_off = robot_space & ~largest_region(robot_space)
        # no room is closed off; only the insides of the furniture (at most 30 x 30 px each) are
        assert int(closed_off.sum()) <= clutter * (30 / grid.cell) ** 2
        assert bool(robot_space.any()) and bool(grid.blocked[closed_off].all())


def test_objects_never_spawn_inside_shelves_even_with_no_margin():
    # 30 px deep shelves: with spawn_margin 0 an object's centre 10 px from their walls fits inside them
    config = make_scenario("dynamic", layout="warehouse", spawn_margin=0.0, object_speed=0.0)
    world = World(config, 64, seed=1)
    inside = torch.zeros(64, config.total_objects, dtype=torch.bool)
    for x in np.arange(90.0, 700 - 90 - 30 + 1, 110.0):
        px, py = world.obj_pos[..., 0], world.obj_pos[..., 1]
        inside |= (px > x) & (px < x + 30) & (py > 90) & (py < 410)
    assert not inside.any()
    space = FreeSpace.of(config, torch.tensor(wall_segments(config)))
    assert space.blocked is not None and bool(space.blocked[40, 20]) and not bool(space.blocked[40, 14])


def test_a_larger_world_keeps_the_observation_and_scales_the_counts_with_the_free_area():
    small = make_scenario("dynamic", layout="procedural", object_counts="free_area")
    large = make_scenario("dynamic", layout="procedural", width=1400, height=1000, object_counts="free_area")
    fixed = make_scenario("dynamic", layout="procedural", width=1400, height=1000)
    assert fixed.total_objects == 50 and 30 <= small.total_objects <= 50
    assert 3.0 < large.total_objects / small.total_objects < 5.0  # four times the area, somewhat fewer walls
    assert large.num_targets == round(25 * large.count_scale)
    world = World(large, 8, seed=0)
    assert world.obs.shape == (8, 152) and world.num_objects == large.total_objects
    for _ in range(30):
        world.step(torch.randint(0, 4, (8,)))
    ranges = world.obs[:, :150].reshape(8, 30, 5)[..., :3]
    assert (ranges >= 0).all() and (ranges <= 1).all() and world.laser.max_range == 120
    assert ((world.robot_pos >= 0) & (world.robot_pos <= torch.tensor([1400.0, 1000.0]))).all()
    office = make_scenario("dynamic", object_counts="free_area")
    assert office.total_objects == 50  # the office's own counts, whatever the field says


def test_bad_layout_values_are_refused_naming_the_field():
    with pytest.raises(ConfigError, match=r"floorplan\.door_width"):
        make_scenario("dynamic", layout="procedural", floorplan={"door_width": 20})
    with pytest.raises(ConfigError, match=r"floorplan\.room_min"):
        make_scenario("dynamic", layout="procedural", floorplan={"room_min": 40})
    with pytest.raises(ConfigError, match="layout: warehouse needs a world of at least 210 x 300"):
        make_scenario("dynamic", layout="warehouse", height=250, n_targets=2, n_obstacles=2)
    with pytest.raises(ConfigError, match=r"walls\[0\]: must be a list of numbers"):
        make_scenario("dynamic", layout="custom", walls=[[0, True, 20, 20]])
    with pytest.raises(ConfigError, match="map: the map layout needs a map file"):
        make_scenario("dynamic", layout="map")
    with pytest.raises(ConfigError, match="map: is read only by layout map"):
        make_scenario("dynamic", map="apartment")


def compose_demo(*overrides):
    schema.register()
    with initialize_config_dir(config_dir=schema.CONF_DIR, version_base="1.3"):
        return OmegaConf.to_object(compose(config_name="demo", overrides=list(overrides)))


def test_integer_coordinates_compose_wherever_floats_do():
    cfg = compose_demo("scenario.layout=custom", "scenario.walls=[[0,250,220,250]]", "scenario.robot_start=[50,60]")
    assert cfg.scenario.walls == [[0.0, 250.0, 220.0, 250.0]] and cfg.scenario.robot_start == [50.0, 60.0]
    assert all(isinstance(v, float) for v in cfg.scenario.walls[0])
    cfg = compose_demo("scenario.layout=procedural", "scenario.layout_seed=3", "scenario.width=900")
    assert cfg.scenario.layout is Layout.procedural and cfg.scenario.width == 900.0


def test_each_ray_is_drawn_up_to_what_it_senses_and_the_path_behind_the_robot():
    config = make_scenario("dynamic", layout="open", n_targets=0, n_obstacles=0, robot_start=[60.0, 250.0])
    world = World(config, 1, seed=0)
    ends, sensed = ray_hits(world)
    # ray 15 points along -x (180 degrees): it meets the border 60 px away; ray 0 along +x senses nothing
    assert sensed[15] == 0 and np.allclose(ends[15], [0.0, 250.0], atol=1e-3)
    assert sensed[0] == -1 and np.allclose(ends[0], [180.0, 250.0], atol=1e-3)
    image = render_world(world, path=[[300.0, 100.0], [200.0, 100.0], [200.0, 200.0]])
    assert tuple(image[250, 150]) == RAY and tuple(image[250, 185]) != RAY  # ray 0 stops at its range
    assert tuple(image[100, 250]) == PATH and tuple(image[150, 200]) == PATH

    config = make_scenario("dynamic", layout="open", n_targets=1, n_obstacles=0, robot_start=[100.0, 250.0])
    world = World(config, 1, seed=0)
    world.obj_pos[0, 0] = torch.tensor([160.0, 250.0])  # a target 60 px along +x: ray 0 ends on its surface
    world.obs = world.sense()
    ends, sensed = ray_hits(world)
    assert sensed[0] == 1 and np.allclose(ends[0], [150.0, 250.0], atol=1e-3)


@pytest.mark.parametrize(
    "layout",
    [["scenario.layout=procedural", "scenario.layout_seed=2"], ["scenario.layout=map", "scenario.map=apartment"]],
)
def test_the_demo_draws_a_generated_or_loaded_layout(tmp_path, monkeypatch, layout):
    from qnav.cli import demo

    run = tmp_path / "run"
    argv = ["qnav demo", *layout, "steps=20", "gif_every=10", "num_worlds=2", f"hydra.run.dir={run}"]
    monkeypatch.setattr(sys, "argv", argv)
    demo.main()
    picture = np.asarray(Image.open(run / "demo.png").convert("RGB"))
    expected = (601, 801) if "scenario.map=apartment" in layout else (501, 701)
    assert picture.shape[:2] == expected
    assert (picture.reshape(-1, 3) == PATH).all(-1).any()  # the path so far is on it
    assert Path(run / "demo.gif").stat().st_size > 0


@pytest.mark.slow
def test_train_across_a_pool_of_generated_plans_end_to_end(tmp_path, run_qnav):
    """`qnav train scenario.layout=procedural scenario.layout_pool=4`: a fresh plan per episode, a brain."""
    pool = ["scenario.layout=procedural", "scenario.layout_pool=4", "scenario.max_steps=60"]
    result = run_qnav.train(*pool, f"hydra.run.dir={tmp_path / 'run'}")
    assert result.returncode == 0, result.stderr[-3000:]
    brain = json.loads((tmp_path / "run" / "brain" / "brain.json").read_text())
    assert brain["scenario"]["layout"] == "procedural" and brain["scenario"]["layout_pool"] == 4


@pytest.mark.slow
@pytest.mark.parametrize("where", [{"layout": "procedural", "layout_seed": 3}, {"layout": "map", "map": "apartment"}])
def test_astar_and_the_dynamic_window_reach_goals_on_a_plan_and_a_map(where):
    from qnav.eval import evaluate
    from qnav.planning import Navigator

    config = make_scenario("office_goal_static", n_obstacles=0, **where)
    navigator = Navigator("dwa")
    figures = evaluate(config, navigator.act, 8, 500, (0,), guide=navigator).figures
    assert figures["success_rate"] >= 0.75 and figures["collision_rate"] == 0

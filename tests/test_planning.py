"""The goal task and global planning: grid, A*, distance fields, waypoints, combination modes end to end."""

import math

import mlflow
import pandas as pd
import pytest
import torch

from qnav.agents.brain import save_brain
from qnav.agents.config import NetworkConfig
from qnav.agents.networks import QNetwork
from qnav.eval import evaluate
from qnav.eval.metrics import episode_table, goal_figures
from qnav.planning import DistanceFields, GeodesicLength, Guide, Navigator, astar, occupancy_grid, path_length
from qnav.sim import ConfigError, World, make_scenario
from qnav.sim.geometry import segment_distance, segments_cross
from qnav.sim.layouts import wall_segments

OFFICE = make_scenario("office_goal_static")
WALLS = torch.tensor(wall_segments(OFFICE))


def clearance_to_walls(points):
    return segment_distance(points, WALLS[:, :2], WALLS[:, 2:] - WALLS[:, :2])


def densify(path, step=1.0):
    """Points every `step` along a polyline."""
    out = [path[:1]]
    for a, b in zip(path[:-1], path[1:], strict=True):
        n = max(int((b - a).norm() / step), 1)
        out.append(a + (b - a) * torch.linspace(0, 1, n + 1)[1:, None])
    return torch.cat(out)


def test_astar_goes_from_room_to_room_through_the_doorways_and_never_through_a_wall():
    grid = occupancy_grid(OFFICE, resolution=5.0)
    start, goal = torch.tensor([200.0, 250.0]), torch.tensor([500.0, 250.0])  # inside room A, inside room B
    path = astar(grid, start, goal)
    assert path is not None and torch.equal(path[0], start) and torch.equal(path[-1], goal)
    assert not segments_cross(path[:-1], path[1:], WALLS[:, :2], WALLS[:, 2:]).any()
    assert (path[:, 0] < 100).any(), "leaves room A by its doorway (its open left side)"
    assert ((path[:, 1] < 100) | (path[:, 1] > 400)).any(), "goes round a room's wall to room B's doorway"
    assert path_length(path) > 1.5 * (goal - start).norm()
    # the grid's inflation keeps the whole path (between cells too) a robot radius from every wall
    assert clearance_to_walls(densify(path)).min() >= OFFICE.robot_radius
    free = grid.centres()[grid.free]
    assert clearance_to_walls(free).min() > grid.inflation


def test_no_path_into_a_closed_room():
    closed = make_scenario(
        "office_goal_static",
        layout="custom",
        walls=[[300, 150, 500, 150], [500, 150, 500, 350], [500, 350, 300, 350], [300, 350, 300, 150]],
    )
    grid = occupancy_grid(closed)
    assert astar(grid, torch.tensor([100.0, 100.0]), torch.tensor([400.0, 250.0])) is None
    inside = grid.cell(torch.tensor([[400.0, 250.0]]))
    field = DistanceFields(grid)(inside)[0].reshape(grid.shape)
    outside = grid.cell(torch.tensor([100.0, 100.0]))
    assert torch.isinf(field[outside[0], outside[1]]) and field[inside[0, 0], inside[0, 1]] == 0


def test_nearest_free_keeps_free_cells_and_moves_each_occupied_one_to_its_nearest_free_cell():
    grid = occupancy_grid(OFFICE, resolution=10.0)
    free = grid.free.nonzero()
    cells = torch.cartesian_prod(torch.arange(grid.shape[0]), torch.arange(grid.shape[1]))[::7]  # free and not
    occupied = ~grid.free[cells[:, 0], cells[:, 1]]
    assert occupied.any() and not occupied.all()
    moved = grid.nearest_free(cells)
    assert torch.equal(moved[~occupied], cells[~occupied])
    assert grid.free[moved[:, 0], moved[:, 1]].all()
    nearest = (cells[:, None] - free[None]).abs().sum(-1).amin(-1)  # city-block distance to the nearest free cell
    assert torch.equal((moved - cells).abs().sum(-1), nearest)
    assert torch.equal(grid.nearest_free(cells[~occupied]), cells[~occupied])  # none occupied: as given


def test_distance_field_agrees_with_astar():
    grid = occupancy_grid(OFFICE, resolution=10.0)
    start, goal = torch.tensor([650.0, 450.0]), torch.tensor([250.0, 200.0])
    cells = grid.nearest_free(grid.cell(torch.stack([start, goal])))
    field = DistanceFields(grid)(cells[1:])[0].reshape(grid.shape)
    cell_path = astar(grid, grid.point(cells[0]), grid.point(cells[1]))
    assert float(field[cells[0, 0], cells[0, 1]]) == pytest.approx(path_length(cell_path), rel=1e-5)


def test_geodesic_length_is_the_any_angle_shortest_way():
    # one wall hanging from the top border to y = 300: from (200, 100) to (500, 100) the way wraps its end, a disc
    # of radius 12: two tangents of sqrt(250^2 - 12^2) and an arc of 12 * (286.26 - 2 * 87.25) degrees
    hanging = make_scenario("office_goal_static", layout="custom", walls=[[350, 0, 350, 300]])
    geodesic = GeodesicLength(wall_segments(hanging), clearance=12.0)
    tangent = math.sqrt(250**2 - 12**2)
    arc = 12 * (2 * math.pi - 2 * math.atan(150 / 200) - 2 * math.acos(12 / 250))
    starts, goals = torch.tensor([[200.0, 100.0], [200.0, 100.0]]), torch.tensor([[500.0, 100.0], [300.0, 400.0]])
    around, open_line = geodesic(starts, goals).tolist()
    assert around == pytest.approx(2 * tangent + arc, rel=5e-3)  # the 8-sided polygon's excess: 0.2% here
    assert open_line == pytest.approx(math.hypot(100, 300))  # in sight: the straight line
    closed = make_scenario(
        "office_goal_static",
        layout="custom",
        walls=[[300, 150, 500, 150], [500, 150, 500, 350], [500, 350, 300, 350], [300, 350, 300, 150]],
    )
    inside = GeodesicLength(wall_segments(closed), clearance=10.0)(starts[:1], torch.tensor([[400.0, 250.0]]))
    assert math.isinf(inside.item())
    # in the office: never longer than A*'s grid path (inflated by 2 px more), never shorter than the straight line
    world = World(OFFICE, 8, seed=3)
    lengths = GeodesicLength(wall_segments(OFFICE), OFFICE.robot_radius)(world.robot_pos, world.goal)
    grid = occupancy_grid(OFFICE, resolution=5.0)
    for start, goal, length in zip(world.robot_pos, world.goal, lengths, strict=True):
        assert (goal - start).norm() < length <= path_length(astar(grid, start, goal)) + 1e-3


def test_goal_task_episodes_start_out_of_sight_and_end_at_the_goal():
    world = World(OFFICE, 64, seed=0)
    gap = (world.goal - world.robot_pos).norm(dim=-1)
    assert (gap >= OFFICE.goal_min_distance).all()
    inner = WALLS[4:]
    assert segments_cross(world.robot_pos, world.goal, inner[:, :2], inner[:, 2:]).all()
    assert torch.equal(world.beacon, world.goal)
    # put robot 0 next to its goal: the next tick reaches it, pays reward.goal and ends the episode
    world.robot_pos[0] = world.goal[0] + torch.tensor([3.0, 0.0])
    world.robot_vel[0] = 0.0
    out = world.step(torch.zeros(64, dtype=torch.long))
    assert out.reached[0] and out.terminated[0] and not out.truncated[0]
    assert out.reward[0] >= OFFICE.reward.goal - 0.2
    with pytest.raises(ConfigError, match="max_steps"):
        make_scenario("office_goal_static", max_steps=None)
    with pytest.raises(ConfigError, match="chase"):
        World(make_scenario("dynamic"), 2).attach(object())


def test_guide_waypoints_lead_along_the_path_and_show_as_the_target():
    world = World(OFFICE, 32, seed=1)
    guide = Guide(world)
    world.attach(guide)
    offset = guide.waypoint - world.robot_pos
    half_cell = guide.grid.resolution * 2**0.5 / 2  # candidates are cells around the robot's cell
    assert (offset.norm(dim=-1) <= guide.lookahead + half_cell).all()
    assert torch.equal(world.beacon, guide.waypoint)
    walls = torch.tensor(wall_segments(OFFICE))
    assert not segments_cross(world.robot_pos, guide.waypoint, walls[:, :2], walls[:, 2:]).any()
    # moving to the waypoint shortens the way to the goal
    assert (guide.path_distance(guide.waypoint) < guide.path_distance(world.robot_pos)).all()
    targets = world.obs[:, 1:150:5]  # the target-range slot of each ray
    assert (targets < 1).any(-1).float().mean() > 0.9, "the waypoint is within laser range and sight"


def test_goal_metrics_on_a_scripted_run():
    rows = []
    for episode, (length, outcome) in enumerate([(5, "success"), (3, "collision"), (4, "timeout"), (7, "success")]):
        for t in range(length):
            last = t == length - 1
            rows.append(
                {
                    "episode": episode,
                    "reward": 0.0,
                    "caught": 0,
                    "clearance": 20.0,
                    "contacts": int(last and outcome == "collision"),
                    "reached": int(last and outcome == "success"),
                    "moved": 10.0,
                    "done": last,
                }
            )
    steps = pd.DataFrame(rows)
    figures = goal_figures(episode_table(steps))
    assert figures == {
        "success_rate": 0.5,
        "collision_rate": 0.25,
        "timeout_rate": 0.25,
        "time_to_goal": 6.0,
        "path_length": 60.0,
    }
    # with each episode's geodesic length: 40 px, so the successes drove 50 and 70 px for 40
    figures = goal_figures(episode_table(steps.assign(geodesic=40.0)))
    assert figures["geodesic_length"] == 40.0
    assert figures["path_ratio"] == pytest.approx((50 / 40 + 70 / 40) / 2)
    assert figures["spl"] == pytest.approx((40 / 50 + 40 / 70) / 4)  # failures count 0
    assert figures["geodesic_speed"] == pytest.approx((40 / 5 + 40 / 7) / 2)


@pytest.mark.heavy
def test_path_following_reaches_goals_in_an_empty_office():
    empty = make_scenario("office_goal_static", n_obstacles=0)
    navigator = Navigator("follow")
    evaluation = evaluate(empty, navigator.act, 16, 400, (0, 1), guide=navigator)
    figures = evaluation.figures
    # Over whole episodes (those still running at tick 400 run on to their end) some time out: the follower
    # can stall against a door frame. Over the episodes that ended inside the window it looked like > 0.9.
    assert figures["success_rate"] > 0.75 and figures["collision_rate"] == 0
    assert figures["success_rate"] + figures["timeout_rate"] == pytest.approx(1)
    assert figures["path_length"] >= empty.goal_min_distance
    # no path beats the geodesic length, but for the goal's tolerance (an episode ends within it of the goal)
    episodes = evaluation.episodes[evaluation.episodes["reached"] > 0]
    assert (episodes["path"] >= episodes["geodesic"] - empty.goal_tolerance).all()
    assert (episodes["geodesic"] >= empty.goal_min_distance).all()
    assert 0 < figures["spl"] <= figures["success_rate"]


@pytest.mark.slow  # a training run and seven evaluations: about three minutes; each mode's own tests run by default
def test_every_combination_mode_runs_end_to_end(tmp_path, run_qnav):
    uri = run_qnav.store
    trained = run_qnav.train(
        "scenario=office_goal_dynamic", "planner.mode=waypoint", f"hydra.run.dir={tmp_path / 'train'}"
    )
    assert trained.returncode == 0, trained.stderr[-3000:]
    save_brain(tmp_path / "chase", QNetwork(NetworkConfig(), 152), make_scenario("dynamic"))
    from qnav.cli import main

    tiny = ["num_envs=4", "steps=80", "seeds=[0,1]", "record_steps=80", "gif_every=20", "scenario.max_steps=120"]
    tiny.append(f"tracking.tracking_uri={uri}")
    methods = {
        "brain+waypoint": ["policy=brain", f"brain={tmp_path / 'train' / 'brain'}", "planner.mode=waypoint"],
        "brain+shield": ["policy=brain", f"brain={tmp_path / 'train' / 'brain'}", "planner.mode=shield"],
        "brain+arbitration": ["policy=brain", f"brain={tmp_path / 'chase'}", "planner.mode=arbitration"],
        "path_follow": ["planner.mode=follow"],
        "potential_field+waypoint": ["policy=potential_field", "planner.mode=waypoint"],
        "astar+dwa": ["planner.mode=dwa"],
        "oracle": ["planner.mode=oracle", "planner.oracle.samples=8", "planner.oracle.horizon=10"],
    }
    for label, overrides in methods.items():
        main(["evaluate", "scenario=office_goal_dynamic", *tiny, *overrides, f"hydra.run.dir={tmp_path / label}"])
        assert (tmp_path / label / "episode.gif").exists()
    mlflow.set_tracking_uri(uri)
    runs = mlflow.search_runs(experiment_names=["qnav-office_goal_dynamic"], output_format="list")
    evaluations = {r.data.tags["qnav.policy"]: r for r in runs if r.data.tags.get("qnav.command") == "evaluate"}
    assert set(methods) <= set(evaluations)
    for label in methods:
        metrics = evaluations[label].data.metrics
        assert {"success_rate", "collision_rate", "timeout_rate", "collision_index_mean"} <= set(metrics), label
        assert "| success_rate |" in (tmp_path / label / "summary.md").read_text()
    assert 0 <= evaluations["brain+shield"].data.metrics["shield_override_rate"] <= 1


def mapped_doorway(map_obstacles: bool):
    """One world split by a wall at x = 350 with an upper and a lower doorway, a still obstacle standing in the
    upper one, right on the way from the robot (280, 135) to its goal (500, 135); the guide attached."""
    split = make_scenario(
        "office_goal_static",
        layout="custom",
        walls=[[350, 0, 350, 100], [350, 170, 350, 330], [350, 400, 350, 500]],
        n_obstacles=1,
        goal_behind_wall=False,
    )
    world = World(split, 1, seed=0)
    world.robot_pos[0], world.robot_vel[0], world.goal[0] = (
        torch.tensor([280.0, 135.0]),
        0.0,
        torch.tensor([500.0, 135.0]),
    )
    world.obj_pos[0, 0], world.obj_vel[0, 0] = torch.tensor([350.0, 135.0]), 0.0
    guide = Guide(world, map_obstacles=map_obstacles)
    world.attach(guide)  # reads the laser: ray 0 (+x) sees the obstacle 60 px ahead
    return world, guide


def test_a_mapped_obstacle_sends_the_path_through_the_other_doorway():
    world, guide = mapped_doorway(map_obstacles=True)
    direct = float(guide.path_distance(world.robot_pos))
    assert direct < 250 and not guide.blocked.any(), "the first update comes before any reading"
    guide.update(world)  # marks what the reading saw, and searches again
    assert guide.replans == 1 and guide.blocked.any()
    assert float(guide.path_distance(world.robot_pos)) > direct + 200, "round by the lower doorway"
    assert float(guide.waypoint[0, 1]) > 135 + 20, "the waypoint leads down, toward the lower doorway"
    doorway = guide.grid.cell(world.obj_pos[:, 0])[0]
    assert guide.blocked[0, doorway[0] * guide.grid.shape[1] + doorway[1]], "the obstacle's own cell is marked"
    guide.update(world)  # the same reading again: nothing new, no search
    assert guide.replans == 1
    world.reset(torch.ones(1, dtype=torch.bool))  # a new episode (a new goal) forgets the marks
    assert not guide.blocked.any()
    # without the map, the path stays in the blocked doorway
    world, guide = mapped_doorway(map_obstacles=False)
    guide.update(world)
    assert float(guide.path_distance(world.robot_pos)) == pytest.approx(direct)
    assert abs(float(guide.waypoint[0, 1]) - 135) < 10

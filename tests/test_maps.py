"""Map files as layouts (docs/world.md, layout `map`): ROS map_server maps and segment files read into walls, the
shipped maps, and one clear line for a bad map file."""

import json
import subprocess
import sys

import pytest
import torch

from qnav.planning import DistanceFields, occupancy_grid
from qnav.sim import ConfigError, World, make_scenario
from qnav.sim.layouts import grid_of, wall_segments
from qnav.sim.maps import SHIPPED, grid_segments, load, write_ros_map, write_shipped

CELL = 5.0  # the shipped maps' cells: 0.125 m at 40 px per metre


def test_the_shipped_maps_are_what_the_generator_writes(tmp_path):
    written = write_shipped(tmp_path)
    assert sorted(p.name for p in written) == ["apartment.yaml", "depot.yaml", "loop.json"]
    for name in ("apartment.yaml", "apartment.pgm", "depot.yaml", "depot.pgm", "loop.json"):
        assert (tmp_path / name).read_bytes() == (SHIPPED / name).read_bytes(), name


@pytest.mark.parametrize(("name", "size"), [("apartment", (800, 600)), ("depot", (1000, 600)), ("loop", (900, 600))])
def test_a_shipped_map_loads_by_name_with_few_segments_on_the_cells_edges(name, size):
    config = make_scenario("dynamic", layout="map", map=name)
    assert (config.width, config.height) == size
    segments = torch.tensor(wall_segments(config))
    assert len(segments) < 60  # each straight wall is one segment, not one per cell
    if name != "loop":  # a grid map's walls lie on the cells' edges exactly
        assert torch.equal(segments, (segments / CELL).round() * CELL)
    world = World(config, 16, seed=0)
    assert world.obs.shape == (16, 152)
    grid = grid_of(config)
    rows = (world.obj_pos[..., 1] / grid.cell).long()
    cols = (world.obj_pos[..., 0] / grid.cell).long()
    assert not grid.blocked[rows, cols].any()


def test_nothing_spawns_in_a_closed_room_or_inside_a_solid_wall():
    config = make_scenario("dynamic", layout="map", map="apartment", object_speed=0.0)
    world = World(config, 64, seed=2)
    for pos in (world.obj_pos, world.robot_pos[:, None]):
        x, y = pos[..., 0], pos[..., 1]
        assert not ((x > 600) & (y > 420)).any()  # the store room has no doorway
        assert ((x > 20) & (x < 780) & (y > 20) & (y < 580)).all()  # the outer walls are 20 px thick


def test_an_occupancy_grid_becomes_its_cells_edges_merged():
    blocked = torch.zeros(6, 8, dtype=torch.bool)
    blocked[2:4, 1:5] = True  # a 4 x 2 cell block
    blocked[2:5, 6] = True  # a 1 x 3 column
    segments = sorted(grid_segments(blocked, 2.0))  # tolerance 0: the edges themselves
    block = [(2, 4, 10, 4), (2, 8, 10, 8), (2, 4, 2, 8), (10, 4, 10, 8)]
    column = [(12, 4, 14, 4), (12, 10, 14, 10), (12, 4, 12, 10), (14, 4, 14, 10)]
    assert segments == sorted(tuple(float(v) for v in seg) for seg in block + column)


def test_thresholds_negate_and_a_plain_pgm(tmp_path):
    # a plain (P2) image, negated: high values are occupied; 50 of 100 is unknown, which counts as a wall
    pixels = [[0] * 40 for _ in range(30)]
    for col in range(10, 20):
        pixels[15][col] = 100
    pixels[5][5] = 50
    image = "P2\n# a comment\n40 30\n100\n" + "\n".join(" ".join(map(str, row)) for row in pixels) + "\n"
    (tmp_path / "grid.pgm").write_text(image)
    (tmp_path / "map.yaml").write_text(
        "image: grid.pgm\nresolution: 0.05\norigin: [-1.0, -1.0, 0.0]\nnegate: 1\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.25\n"
    )
    loaded = load(str(tmp_path / "map.yaml"), scale=40.0, tolerance=0.0)
    assert (loaded.width, loaded.height, loaded.cell) == (80.0, 60.0, 2.0)
    assert loaded.blocked[15, 10:20].all() and loaded.blocked[5, 5] and int(loaded.blocked.sum()) == 11
    assert sorted(loaded.segments)[:2] == [(10.0, 10.0, 10.0, 12.0), (10.0, 10.0, 12.0, 10.0)]


def test_a_yaml_segment_file_and_integer_coordinates(tmp_path):
    (tmp_path / "walls.yaml").write_text(
        "width: 600\nheight: 400\nwalls:\n  - [100, 0, 100, 300]\n  - [300, 100, 300, 400]\n"
    )
    config = make_scenario("dynamic", layout="map", map=str(tmp_path / "walls.yaml"))
    assert (config.width, config.height) == (600.0, 400.0)
    assert wall_segments(config)[4:] == [[100.0, 0.0, 100.0, 300.0], [300.0, 100.0, 300.0, 400.0]]


def bad_map(tmp_path, name: str, text: str | bytes, image: bytes | None = None) -> str:
    path = tmp_path / name
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    if image is not None:
        (tmp_path / "grid.pgm").write_bytes(image)
    return str(path)


ROS = "image: grid.pgm\nresolution: {}\norigin: [0, 0, 0]\noccupied_thresh: 0.65\nfree_thresh: 0.196\nnegate: 0\n"
PGM_FREE = b"P5\n4 3\n255\n" + bytes([254] * 12)


@pytest.mark.parametrize(
    ("name", "text", "image", "message"),
    [
        ("map.yaml", "image: [grid.pgm\n", None, "malformed YAML (line 2)"),
        ("map.json", '{"width": 3,', None, "malformed JSON"),
        ("map.txt", "width: 3", None, "must be a .yaml"),
        ("map.yaml", "- 1\n- 2\n", None, "must be a mapping"),
        ("map.yaml", "size: 3\n", None, "names neither an image"),
        ("map.yaml", ROS.format("fine"), PGM_FREE, "resolution must be a number, got 'fine'"),
        ("map.yaml", ROS.format(0), PGM_FREE, "resolution must be > 0, got 0"),
        ("map.yaml", ROS.format(0.05), b"P6\n4 3\n255\n" + bytes(36), "is neither a PGM (P5 or P2) nor a PNG image"),
        ("map.yaml", ROS.format(0.05), b"P5\n4 3\n255\n" + bytes([0] * 12), "the map has no free cell"),
        ("map.yaml", ROS.format(0.05), b"P5\n4 3\n255\n" + bytes(5), "holds fewer pixels than 4 x 3"),
        ("map.yaml", ROS.format(0.05), PGM_FREE, "leaves no free space that the robot fits in"),
        ("map.yaml", ROS.format(0.05), None, "its image"),
        ("walls.json", json.dumps({"width": 100, "height": 100, "walls": [[0, 0, 0]]}), None, "walls[0] must be"),
        ("walls.json", json.dumps({"width": 100, "height": 100, "walls": [[0, 0, 150, 0]]}), None, "lies outside"),
    ],
)
def test_a_bad_map_file_is_one_line_naming_the_file_and_the_problem(tmp_path, name, text, image, message):
    path = bad_map(tmp_path, name, text, image)
    with pytest.raises(ConfigError) as error:
        make_scenario("dynamic", layout="map", map=path)
    line = str(error.value)
    assert line.startswith(f"map: {path}") and message in line and "\n" not in line


@pytest.mark.subprocess  # the command's exit code
def test_a_missing_map_ends_the_command_with_exit_code_2_and_creates_nothing(tmp_path):
    run = tmp_path / "run"
    args = [sys.executable, "-m", "qnav.cli", "demo", "scenario.layout=map", f"scenario.map={tmp_path / 'no.yaml'}"]
    result = subprocess.run([*args, f"hydra.run.dir={run}"], capture_output=True, text=True, timeout=300)
    assert result.returncode == 2
    assert result.stderr.strip() == f"qnav: invalid config: map: {tmp_path / 'no.yaml'}: no such file"
    assert not run.exists()


def test_a_ros_map_written_by_qnav_reads_back_as_the_same_grid(tmp_path):
    blocked = torch.zeros(20, 30, dtype=torch.bool)
    blocked[:, 0] = blocked[0] = True
    blocked[8:12, 10:20] = True
    write_ros_map(tmp_path, "room", blocked, resolution=0.1)
    loaded = load(str(tmp_path / "room.yaml"), scale=40.0)
    assert torch.equal(loaded.blocked, blocked) and loaded.cell == pytest.approx(4.0)


@pytest.mark.slow
def test_evaluate_on_a_loaded_map_end_to_end(tmp_path):
    tiny = ["num_envs=2", "steps=60", "seeds=[0]", "record_steps=60", "gif_every=20", "scenario.max_steps=80"]
    args = [sys.executable, "-m", "qnav.cli", "evaluate", "policy=potential_field", *tiny, "progress=false"]
    args += ["scenario.layout=map", f"scenario.map={SHIPPED / 'depot.yaml'}", f"hydra.run.dir={tmp_path / 'run'}"]
    args += [f"tracking.tracking_uri=sqlite:///{tmp_path / 'mlflow.db'}"]
    result = subprocess.run(args, capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "| reward_per_step |" in result.stdout and (tmp_path / "run" / "trajectory.png").exists()


def test_the_path_search_sees_only_the_reachable_space_of_a_map():
    config = make_scenario("office_goal_static", layout="map", map="apartment")
    grid = occupancy_grid(config, resolution=5.0)
    centres = grid.centres()[grid.free]
    assert len(centres) > 1000
    assert not ((centres[:, 0] > 600) & (centres[:, 1] > 420)).any()  # not in the closed store room
    assert ((centres > 20) & (centres < torch.tensor([780.0, 580.0]))).all()  # nor inside the outer walls
    world = World(config, 8, seed=0)
    start, goal = grid.nearest_free(grid.cell(world.robot_pos)), grid.nearest_free(grid.cell(world.goal))
    distance = DistanceFields(grid)(goal)  # (8, cells)
    reachable = distance[torch.arange(8), start[:, 0] * grid.shape[1] + start[:, 1]]
    assert torch.isfinite(reachable).all() and (reachable >= 250).all()  # every goal reachable, and far


def test_a_diagonal_wall_is_a_few_segments_within_a_cell_of_its_staircase():
    rows, cols = torch.meshgrid(torch.arange(60), torch.arange(80), indexing="ij")
    blocked = ((rows - 0.6 * cols).abs() < 4) | (rows < 2)  # a band at about 31 degrees, and a straight wall
    exact = grid_segments(blocked, 1.0)
    simple = grid_segments(blocked, 1.0, tolerance=1.0)
    assert len(exact) > 100 and len(simple) < 8
    corners = torch.tensor([p for s in exact for p in (s[:2], s[2:])], dtype=torch.float64)
    a = torch.tensor([s[:2] for s in simple], dtype=torch.float64)
    e = torch.tensor([s[2:] for s in simple], dtype=torch.float64) - a
    rel = corners[:, None] - a
    t = ((rel * e).sum(-1) / (e * e).sum(-1)).clamp(0, 1)
    gap = torch.linalg.vector_norm(rel - t[..., None] * e, dim=-1).amin(-1)
    assert gap.max() <= 1.0 + 1e-9  # every corner of the staircase lies within a cell of a wall
    ends = {p for s in simple for p in (s[:2], s[2:])}
    assert ends <= {p for s in exact for p in (s[:2], s[2:])}  # the walls join corners of the cells


def test_a_png_map_reads_as_its_grey_levels(tmp_path):
    from PIL import Image

    pixels = torch.full((30, 40, 3), 254, dtype=torch.uint8)
    pixels[10:20, 5:15] = torch.tensor([0, 0, 0], dtype=torch.uint8)  # occupied
    pixels[0, 0] = torch.tensor([205, 205, 205], dtype=torch.uint8)  # unknown, as map_saver writes it
    Image.fromarray(pixels.numpy()).save(tmp_path / "grid.png")
    (tmp_path / "map.yaml").write_text(ROS.format(0.05).replace("grid.pgm", "grid.png"))
    loaded = load(str(tmp_path / "map.yaml"), scale=40.0)
    assert loaded.blocked.shape == (30, 40) and int(loaded.blocked.sum()) == 101
    assert loaded.blocked[10:20, 5:15].all() and loaded.blocked[0, 0]

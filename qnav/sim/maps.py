"""Map files as layouts (docs/world.md, layout `map`): a ROS map_server map (a YAML file naming a PGM occupancy
grid) or a plain segment file (JSON or YAML), read into the world's walls; and the small maps qnav ships.

An occupancy grid becomes the boundary between its blocked cells (occupied or unknown) and its free cells: chains
of the cells' edges, simplified to within a cell of them (`map_tolerance`), so a straight wall is one segment and a
diagonal one a few, not a staircase. The world's frame is the image's: x along the columns, y down the rows, one cell
`resolution * map_scale` world units wide; the map's origin places nothing. `python -m qnav.sim.make_maps`
writes the shipped maps (qnav/maps).
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from dataclasses import dataclass
from functools import lru_cache
from itertools import pairwise
from pathlib import Path

import torch
from torch import Tensor

from qnav.sim.errors import ConfigError
from qnav.sim.floorplan import Segment, box_sides

SHIPPED = Path(__file__).resolve().parents[1] / "maps"  # qnav/maps: the maps `scenario.map=<name>` finds


@dataclass(frozen=True, eq=False)
class MapData:
    """A map read into world units: its size, its walls (no border box) and, for a grid, its blocked cells."""

    width: float
    height: float
    segments: list[Segment]
    blocked: Tensor | None  # (rows, cols) bool: occupied or unknown; None for a segment file
    cell: float  # world units per grid cell (0 for a segment file)


def resolve(name: str) -> Path:
    """The file `name` names: a path, or the stem of a map shipped in qnav/maps (e.g. `warehouse`)."""
    path = Path(name).expanduser()
    if path.exists() or path.parent != Path("."):
        return path
    for suffix in ("", ".yaml", ".json"):
        shipped = SHIPPED / f"{name}{suffix}"
        if shipped.is_file():
            return shipped
    return path


def load(name: str, scale: float, tolerance: float = 1.0) -> MapData:
    """The map file `name` in world units (`scale` world units per map metre, a grid's walls within `tolerance`
    cells of its cells' edges: see `grid_segments`); a ConfigError names the file and what is wrong with it."""
    path = resolve(name)
    try:
        stamp = path.stat().st_mtime_ns
    except OSError:
        raise ConfigError(f"map: {name}: no such file") from None
    return _load(str(path), stamp, scale, tolerance)


@lru_cache(maxsize=16)
def _load(path: str, stamp: int, scale: float, tolerance: float) -> MapData:
    """`load` of one version of a file (`stamp`: its modification time), read once."""
    source = Path(path)
    if not source.is_file():
        raise ConfigError(f"map: {path}: not a file")
    try:
        text = source.read_text()
    except (OSError, UnicodeDecodeError) as error:
        raise ConfigError(f"map: {path}: cannot be read as text ({error.__class__.__name__})") from None
    document = _parse(source, text)
    if not isinstance(document, dict):
        raise ConfigError(f"map: {path}: must be a mapping (ROS map keys, or width, height and walls)")
    if "image" in document:
        return _grid_map(source, document, scale, tolerance)
    if "walls" in document:
        return _segment_map(source, document)
    raise ConfigError(f"map: {path}: names neither an image (a ROS map) nor walls (a segment file)")


def _parse(source: Path, text: str):
    if source.suffix == ".json":
        try:
            return json.loads(text)
        except json.JSONDecodeError as error:
            raise ConfigError(f"map: {source}: malformed JSON (line {error.lineno}: {error.msg})") from None
    if source.suffix not in (".yaml", ".yml"):
        raise ConfigError(f"map: {source}: must be a .yaml (ROS map or segments) or .json (segments) file")
    try:
        import yaml  # PyYAML: the platform's (Hydra's) dependency; a JSON segment file needs none
    except ImportError:
        raise ConfigError(f"map: {source}: reading YAML needs PyYAML (pip install pyyaml)") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f" (line {mark.line + 1})" if mark is not None else ""
        raise ConfigError(f"map: {source}: malformed YAML{where}") from None


def _number(source: Path, document: dict, key: str, default: float | None = None) -> float:
    value = document.get(key, default)
    if value is None:
        raise ConfigError(f"map: {source}: {key} is missing")
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"map: {source}: {key} must be a number, got {value!r}")
    return float(value)


def _grid_map(source: Path, document: dict, scale: float, tolerance: float) -> MapData:
    """A ROS map_server map: thresholds on the PGM's occupancy, as map_server's trinary mode reads them."""
    resolution = _number(source, document, "resolution")
    if resolution <= 0:
        raise ConfigError(f"map: {source}: resolution must be > 0, got {document['resolution']}")
    occupied = _number(source, document, "occupied_thresh", 0.65)
    free = _number(source, document, "free_thresh", 0.196)
    if not 0 <= free < occupied <= 1:
        raise ConfigError(f"map: {source}: needs 0 <= free_thresh < occupied_thresh <= 1, got {free}, {occupied}")
    negate = document.get("negate", 0)
    if negate not in (0, 1, True, False):
        raise ConfigError(f"map: {source}: negate must be 0 or 1, got {negate!r}")
    mode = document.get("mode", "trinary")
    if mode != "trinary":
        raise ConfigError(f"map: {source}: mode {mode!r} is not read (only trinary: free, occupied, unknown)")
    image = document["image"]
    if not isinstance(image, str):
        raise ConfigError(f"map: {source}: image must be a file name, got {image!r}")
    pixels, max_value = read_image(source.parent / image, source)
    shade = pixels.float() / max_value
    occupancy = shade if negate else 1.0 - shade
    is_free = occupancy < free
    if not bool(is_free.any()):
        raise ConfigError(f"map: {source}: the map has no free cell (free_thresh {free})")
    cell = resolution * scale
    rows, cols = is_free.shape
    return MapData(cols * cell, rows * cell, grid_segments(~is_free, cell, tolerance), ~is_free, cell)


PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def read_image(path: Path, source: Path) -> tuple[Tensor, int]:
    """The grey levels (rows, cols) of a map's image, as int32, and its maximum value: a binary (P5) or plain
    (P2) PGM, or a PNG (map_server reads those too), whose colours are averaged to grey as map_server does."""
    try:
        data = path.read_bytes()
    except OSError:
        raise ConfigError(f"map: {source}: its image {path} does not exist") from None
    if data.startswith(PNG_SIGNATURE):
        return read_png(path, source)
    return read_pgm(data, path, source)


def read_png(path: Path, source: Path) -> tuple[Tensor, int]:
    """A PNG's grey levels by Pillow (the platform's dependency, through matplotlib), colours averaged."""
    try:
        from PIL import Image, UnidentifiedImageError
    except ImportError:
        raise ConfigError(f"map: {source}: reading a PNG image needs Pillow (pip install pillow)") from None
    try:
        with Image.open(path) as image:
            rgb = torch.tensor(list(image.convert("RGB").getdata()), dtype=torch.int32)
            cols, rows = image.size
    except (OSError, UnidentifiedImageError):
        raise ConfigError(f"map: {source}: its image {path.name} is not a readable PNG") from None
    return (rgb.sum(-1) // 3).reshape(rows, cols), 255


def read_pgm(data: bytes, path: Path, source: Path) -> tuple[Tensor, int]:
    """The grey levels (rows, cols) of a binary (P5) or plain (P2) PGM image's bytes, and its maximum value."""
    magic = data[:2]
    if magic not in (b"P5", b"P2"):
        raise ConfigError(f"map: {source}: its image {path.name} is neither a PGM (P5 or P2) nor a PNG image")
    fields, at = [], 2
    while len(fields) < 3:  # width, height, maxval, with comments between them
        while at < len(data) and data[at : at + 1].isspace():
            at += 1
        if data[at : at + 1] == b"#":
            at = data.find(b"\n", at) + 1 or len(data)
            continue
        start = at
        while at < len(data) and not data[at : at + 1].isspace():
            at += 1
        if start == at:
            raise ConfigError(f"map: {source}: its image {path.name} has a truncated header")
        try:
            fields.append(int(data[start:at]))
        except ValueError:
            raise ConfigError(f"map: {source}: its image {path.name} has a malformed header") from None
    cols, rows, max_value = fields
    if cols <= 0 or rows <= 0 or not 0 < max_value < 65536:
        raise ConfigError(f"map: {source}: its image {path.name} has size {cols} x {rows}, maximum {max_value}")
    body = data[at + 1 :]
    if magic == b"P5":
        width = 1 if max_value < 256 else 2
        if len(body) < rows * cols * width:
            raise ConfigError(f"map: {source}: its image {path.name} holds fewer pixels than {cols} x {rows}")
        raw = torch.frombuffer(bytearray(body[: rows * cols * width]), dtype=torch.uint8)
        values = raw.int() if width == 1 else (raw[0::2].int() * 256 + raw[1::2].int())
    else:
        words = body.split()
        if len(words) < rows * cols:
            raise ConfigError(f"map: {source}: its image {path.name} holds fewer pixels than {cols} x {rows}")
        values = torch.tensor([int(w) for w in words[: rows * cols]], dtype=torch.int32)
    return values.reshape(rows, cols).clamp(0, max_value), max_value


def grid_segments(blocked: Tensor, cell: float, tolerance: float = 0.0) -> list[Segment]:
    """The edges between blocked and free cells (the world's edge is left to the border box): with `tolerance`
    0, merged into the longest runs along each grid line, exactly the cells' edges; else traced into chains and
    simplified (Douglas-Peucker) so that no wall leaves the cells' edges by more than `tolerance` cells, which
    turns a diagonal wall's staircase into a few segments."""
    if tolerance > 0:
        walls = {}  # a thin wall's two sides may simplify to the same segment: kept once
        for chain in boundary_chains(blocked):
            for a, b in pairwise(simplified(chain, tolerance)):
                walls.setdefault(tuple(sorted((a, b))), (a[0] * cell, a[1] * cell, b[0] * cell, b[1] * cell))
        return list(walls.values())
    segments: list[Segment] = []
    # horizontal edges: between row r - 1 and row r, for r from 1 up
    horizontal = (blocked[1:] != blocked[:-1]).tolist()
    for r, line in enumerate(horizontal, start=1):
        segments += [(a * cell, r * cell, b * cell, r * cell) for a, b in runs(line)]
    vertical = (blocked[:, 1:] != blocked[:, :-1]).T.tolist()
    for c, line in enumerate(vertical, start=1):
        segments += [(c * cell, a * cell, c * cell, b * cell) for a, b in runs(line)]
    return segments


Point = tuple[int, int]  # a grid corner (column, row)


def boundary_chains(blocked: Tensor) -> list[list[Point]]:
    """The cells' boundary edges as chains of grid corners: each chain ends where other than two edges meet (a
    corner shared by two diagonal cells, or the grid's edge), or closes on itself."""
    neighbours: dict[Point, list[Point]] = defaultdict(list)
    for r, line in enumerate((blocked[1:] != blocked[:-1]).tolist(), start=1):
        for c, edge in enumerate(line):
            if edge:
                neighbours[(c, r)].append((c + 1, r))
                neighbours[(c + 1, r)].append((c, r))
    for c, line in enumerate((blocked[:, 1:] != blocked[:, :-1]).T.tolist(), start=1):
        for r, edge in enumerate(line):
            if edge:
                neighbours[(c, r)].append((c, r + 1))
                neighbours[(c, r + 1)].append((c, r))
    ends = [p for p, around in neighbours.items() if len(around) != 2]
    used: set[tuple[Point, Point]] = set()
    chains = []
    for start in [*ends, *neighbours]:  # chains from their ends first; what is left are closed loops
        for step in neighbours[start]:
            if (start, step) in used:
                continue
            chain = [start, step]
            used.update({(start, step), (step, start)})
            while len(neighbours[chain[-1]]) == 2 and chain[-1] != start:
                here, before = chain[-1], chain[-2]
                after = next(p for p in neighbours[here] if p != before)
                used.update({(here, after), (after, here)})
                chain.append(after)
            chains.append(chain)
    return chains


def simplified(chain: list[Point], tolerance: float) -> list[Point]:
    """The chain's corners that Douglas-Peucker keeps with `tolerance`; a closed chain is first cut at the corner
    farthest from its start."""
    if chain[0] == chain[-1] and len(chain) > 3:
        x0, y0 = chain[0]
        far = max(range(len(chain)), key=lambda i: (chain[i][0] - x0) ** 2 + (chain[i][1] - y0) ** 2)
        return simplified(chain[: far + 1], tolerance)[:-1] + simplified(chain[far:], tolerance)
    keep = [False] * len(chain)
    keep[0] = keep[-1] = True
    stack = [(0, len(chain) - 1)]
    while stack:
        first, last = stack.pop()
        worst, at = -1.0, None
        for i in range(first + 1, last):
            distance = point_segment_distance(chain[i], chain[first], chain[last])
            if distance > worst:
                worst, at = distance, i
        if at is not None and worst > tolerance:
            keep[at] = True
            stack += [(first, at), (at, last)]
    return [p for p, kept in zip(chain, keep, strict=True) if kept]


def point_segment_distance(p: Point, a: Point, b: Point) -> float:
    ex, ey = b[0] - a[0], b[1] - a[1]
    rx, ry = p[0] - a[0], p[1] - a[1]
    length2 = ex * ex + ey * ey
    t = 0.0 if length2 == 0 else min(1.0, max(0.0, (rx * ex + ry * ey) / length2))
    return math.hypot(rx - t * ex, ry - t * ey)


def runs(line: list[bool]) -> list[tuple[int, int]]:
    """[start, end) of each run of True."""
    runs, start = [], None
    for i, value in enumerate(line):
        if value and start is None:
            start = i
        elif not value and start is not None:
            runs.append((start, i))
            start = None
    if start is not None:
        runs.append((start, len(line)))
    return runs


def _segment_map(source: Path, document: dict) -> MapData:
    """A segment file: `width`, `height` and `walls` ([x1, y1, x2, y2] each) in world units."""
    width, height = _number(source, document, "width"), _number(source, document, "height")
    if width <= 0 or height <= 0:
        raise ConfigError(f"map: {source}: width and height must be > 0, got {width} x {height}")
    walls = document["walls"]
    if not isinstance(walls, list):
        raise ConfigError(f"map: {source}: walls must be a list of [x1, y1, x2, y2], got {walls!r}")
    segments = []
    for i, seg in enumerate(walls):
        numbers = isinstance(seg, list) and all(isinstance(v, int | float) and not isinstance(v, bool) for v in seg)
        if not numbers or len(seg) != 4:
            raise ConfigError(f"map: {source}: walls[{i}] must be [x1, y1, x2, y2], got {seg!r}")
        x1, y1, x2, y2 = map(float, seg)
        if (x1, y1) == (x2, y2):
            raise ConfigError(f"map: {source}: walls[{i}] has zero length: {seg}")
        if min(x1, x2, y1, y2) < 0 or max(x1, x2) > width or max(y1, y2) > height:
            raise ConfigError(f"map: {source}: walls[{i}] {seg} lies outside the {width:g} x {height:g} world")
        segments.append((x1, y1, x2, y2))
    return MapData(width, height, segments, None, 0.0)


# ------------------------------------------------------------------------------------------- the shipped maps
def write_pgm(path: Path, blocked: Tensor) -> None:
    """A binary PGM of an occupancy grid: blocked cells black (0), free cells white (254), as map_saver writes."""
    rows, cols = blocked.shape
    pixels = torch.where(blocked, 0, 254).to(torch.uint8)
    path.write_bytes(f"P5\n{cols} {rows}\n255\n".encode() + bytes(pixels.flatten().tolist()))


def write_ros_map(folder: Path, name: str, blocked: Tensor, resolution: float) -> Path:
    """`name`.yaml and `name`.pgm in `folder`: the occupancy grid as map_server reads it."""
    write_pgm(folder / f"{name}.pgm", blocked)
    meta = folder / f"{name}.yaml"
    meta.write_text(
        f"image: {name}.pgm\nresolution: {resolution}\norigin: [0.0, 0.0, 0.0]\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\nnegate: 0\n"
    )
    return meta


def rasterise(rows: int, cols: int, cell: float, boxes: list[tuple[float, float, float, float]]) -> Tensor:
    """A (rows, cols) grid with the cells inside each box (x0, y0, x1, y1, world units) blocked."""
    blocked = torch.zeros(rows, cols, dtype=torch.bool)
    for x0, y0, x1, y1 in boxes:
        blocked[round(y0 / cell) : round(y1 / cell), round(x0 / cell) : round(x1 / cell)] = True
    return blocked


def shipped_maps() -> dict[str, Tensor]:
    """The ROS maps qnav ships, each a grid of 5 x 5 px cells (0.125 m at the default scale, 40 px per metre).

    `apartment` (800 x 600): thick outer walls, five rooms and a hall with doorways, a closed store room (its
    free cells unreachable, so nothing spawns there). `depot` (1000 x 600): three rows of shelves with aisles and
    a loading bay, 25 cm wall thickness throughout."""
    cell = 5.0
    t = 10.0  # wall thickness in world units (two cells)
    apartment = [
        (0, 0, 800, 20), (0, 580, 800, 600), (0, 0, 20, 600), (780, 0, 800, 600),  # outer walls
        (300, 0, 300 + t, 150), (300, 210, 300 + t, 380), (300, 440, 300 + t, 600),  # west rooms' wall
        (0, 280, 120, 280 + t), (180, 280, 300, 280 + t),  # between the west rooms
        (520, 0, 520 + t, 100), (520, 160, 520 + t, 250),  # the north-east room
        (520, 250, 620, 250 + t), (680, 250, 800, 250 + t),
        (600, 420, 800, 420 + t), (600, 420, 600 + t, 600),  # the closed store room (no doorway)
        (400, 300, 460, 360),  # a column in the hall
    ]  # fmt: skip
    depot = [
        (0, 0, 1000, 15),
        (0, 585, 1000, 600),
        (0, 0, 15, 600),
        (985, 0, 1000, 600),  # outer walls
        *[(x, 100, x + 30, 420) for x in range(120, 840, 110)],  # shelves, 80 px aisles between them
        (860, 470, 985, 480),
        (860, 470, 870, 520),  # the loading bay's corner
    ]
    return {
        "apartment": rasterise(120, 160, cell, apartment),
        "depot": rasterise(120, 200, cell, depot),
    }


def write_shipped(folder: Path) -> list[Path]:
    """Write the shipped maps into `folder`: the ROS maps (YAML + PGM) and a segment file (`loop.json`)."""
    folder.mkdir(parents=True, exist_ok=True)
    resolution = 5.0 / 40.0  # 5 px cells at 40 px per metre
    written = [write_ros_map(folder, name, grid, resolution) for name, grid in shipped_maps().items()]
    loop = {
        "width": 900,
        "height": 600,
        "walls": [list(seg) for seg in box_sides(200, 200, 700, 400)] + [[450, 0, 450, 120], [450, 480, 450, 600]],
    }
    (folder / "loop.json").write_text(json.dumps(loop, indent=1) + "\n")
    return [*written, folder / "loop.json"]

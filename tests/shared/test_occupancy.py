"""Occupancy grids in map_server's format: the threshold rule, the loader's faults, inflation, metric paths,
the map file's ``occupancy`` key, and the commands that use them (``hallnav route``, ``hallnav map render``)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from hallnav.shared import gridplan
from hallnav.shared.mapfile import MapError, load_map
from hallnav.shared.occupancy import (
    FREE,
    LETHAL,
    OCCUPIED,
    UNKNOWN,
    OccupancyError,
    classify,
    load_occupancy,
    path_length,
    plan_path,
    read_spec,
)

ROOT = Path(__file__).resolve().parents[2]
PLAZA = ROOT / "deploy" / "maps" / "plaza.yaml"

SPEC = """\
image: {image}
resolution: {resolution}
origin: [{ox}, {oy}, {yaw}]
negate: {negate}
occupied_thresh: 0.65
free_thresh: 0.196
mode: {mode}
"""


def write_grid(tmp_path: Path, pixels: np.ndarray, name: str = "g", suffix: str = ".pgm", **over) -> Path:
    """A map_server YAML and its image in tmp_path."""
    assert cv2.imwrite(str(tmp_path / f"{name}{suffix}"), np.asarray(pixels, np.uint8))
    fields = {"image": f"{name}{suffix}", "resolution": 1.0, "ox": 0.0, "oy": 0.0, "yaw": 0.0, "negate": 0,
              "mode": "trinary", **over}
    path = tmp_path / f"{name}.yaml"
    path.write_text(SPEC.format(**fields))
    return path


def open_grid(rows: int, cols: int) -> np.ndarray:
    return np.full((rows, cols), 254, np.uint8)


def plaza_pixels() -> np.ndarray:
    """deploy/maps/plaza.pgm: 32 m x 22 m at 0.1 m/px, origin (-1, -1); walls round a 30 x 20 m plaza with
    gates west, east and north, pillars, two planters across the way, benches and an unknown works area."""
    res, origin = 0.1, (-1.0, -1.0)
    rows, cols = 220, 320
    img = np.full((rows, cols), 205, np.uint8)  # unknown outside the plaza (map_saver's grey)

    def px(x: float, y: float) -> tuple[int, int]:
        return int(round((x - origin[0]) / res)), int(round(rows - (y - origin[1]) / res))

    cv2.rectangle(img, px(-0.3, 20.3), px(30.3, -0.3), 0, -1)   # the boundary wall...
    cv2.rectangle(img, px(0.0, 20.0), px(30.0, 0.0), 254, -1)   # ...round a free plaza
    for x0, y0, x1, y1 in ((-1.0, 8.5, 0.5, 11.5), (29.5, 8.5, 31.0, 11.5), (13.5, 19.5, 16.5, 21.0)):
        cv2.rectangle(img, px(x0, y1), px(x1, y0), 254, -1)    # gates W, E, N
    for x in (5.0, 10.0, 20.0, 25.0):
        for y in (4.0, 16.0):
            cv2.circle(img, px(x, y), 4, 0, -1)                 # pillars, 0.4 m radius
    for x, y in ((8.0, 10.0), (22.0, 10.5)):
        cv2.circle(img, px(x, y), 15, 0, -1)                    # planters, 1.5 m radius
    for x0, y0, x1, y1 in ((14.0, 13.0, 16.0, 13.6), (3.0, 1.0, 5.0, 1.6), (17.0, 6.0, 17.6, 8.0)):
        cv2.rectangle(img, px(x0, y1), px(x1, y0), 0, -1)       # benches
    cv2.rectangle(img, px(11.0, 3.0), px(14.0, 0.0), 205, -1)   # fenced-off works: not known
    return img


# --- map_server's rule ----------------------------------------------------------------------------


def test_threshold_rule_and_negate():
    # p = (255 - v) / 255: v=0 -> 1.0, v=89 -> 0.651 (> 0.65), v=90 -> 0.647, v=205 -> 0.196078 (not < 0.196),
    # v=206 -> 0.192, v=254 -> 0.004
    values = np.array([[0, 89, 90, 205, 206, 254]], np.uint8)
    plain = classify(values, 1.0, (0.0, 0.0)).cells[0].tolist()
    assert plain == [OCCUPIED, OCCUPIED, UNKNOWN, UNKNOWN, FREE, FREE]
    # negate: p = v / 255: v=0 -> free, 166 -> 0.651 occupied, 165 -> 0.647 unknown, 50 -> 0.196 unknown
    values = np.array([[0, 49, 50, 165, 166, 255]], np.uint8)
    negated = classify(values, 1.0, (0.0, 0.0), negate=True).cells[0].tolist()
    assert negated == [FREE, FREE, UNKNOWN, UNKNOWN, OCCUPIED, OCCUPIED]


def test_row_zero_is_the_top_and_origin_the_lower_left(tmp_path):
    pixels = open_grid(4, 6)
    pixels[0, 5] = 0   # top-right pixel occupied
    pixels[3, 0] = 205  # bottom-left unknown
    grid = load_occupancy(write_grid(tmp_path, pixels, resolution=0.5, ox=-1.0, oy=2.0))
    assert grid.shape == (4, 6)
    assert grid.extent == (-1.0, 2.0, 2.0, 4.0)
    # The bottom-left pixel holds the origin's corner; the top-right one the far corner.
    assert tuple(grid.world_to_cell((-0.9, 2.1))) == (3, 0)
    assert grid.cells[tuple(grid.world_to_cell((-0.9, 2.1)))] == UNKNOWN
    assert grid.cells[tuple(grid.world_to_cell((1.9, 3.9)))] == OCCUPIED
    assert np.allclose(grid.cell_to_world((0, 5)), (1.75, 3.75))
    assert np.allclose(grid.cell_to_world((3, 0)), (-0.75, 2.25))
    rc = np.array([[1, 2], [3, 4]])
    assert (grid.world_to_cell(grid.cell_to_world(rc)) == rc).all()
    assert not grid.contains((-1.1, 2.5)) and not grid.contains((0.0, 4.01)) and grid.contains((0.0, 3.99))


def test_png_and_negate_from_the_yaml(tmp_path):
    pixels = np.zeros((3, 3), np.uint8)
    pixels[1, 1] = 255
    grid = load_occupancy(write_grid(tmp_path, pixels, suffix=".png", negate=1))
    assert grid.cells[1, 1] == OCCUPIED and (grid.cells == FREE).sum() == 8


@pytest.mark.parametrize(("over", "expect"), [
    ({"yaw": 0.5}, "origin: yaw must be 0"),
    ({"mode": "scale"}, "mode: only 'trinary' is supported, got 'scale'"),
    ({"mode": "raw"}, "mode: only 'trinary'"),
    ({"image": "nope.pgm"}, "image: file"),
    ({"resolution": 0}, "resolution: expected metres per pixel > 0"),
    ({"negate": 2}, "negate: expected 0 or 1"),
])
def test_bad_spec_is_one_line_naming_the_key(tmp_path, over, expect):
    path = write_grid(tmp_path, open_grid(3, 3), **over)
    with pytest.raises(OccupancyError, match=expect) as err:
        read_spec(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_missing_keys_unknown_keys_and_undecodable_image(tmp_path):
    path = write_grid(tmp_path, open_grid(3, 3))
    path.write_text("image: g.pgm\nresolution: 0.1\n")
    with pytest.raises(OccupancyError, match="missing key 'origin'"):
        read_spec(path)
    path.write_text("image: g.pgm\nresolution: 0.1\norigin: [0, 0, 0]\ncolour: red\n")
    with pytest.raises(OccupancyError, match="unknown key 'colour'"):
        read_spec(path)
    (tmp_path / "bad.pgm").write_bytes(b"not an image")
    path.write_text("image: bad.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n")
    spec = read_spec(path)  # defaults: negate 0, thresholds 0.65 / 0.196
    assert (spec.negate, spec.occupied_thresh, spec.free_thresh) == (False, 0.65, 0.196)
    with pytest.raises(OccupancyError, match="image: cannot decode"):
        spec.load()
    with pytest.raises(OccupancyError, match="cannot read occupancy map"):
        read_spec(tmp_path / "absent.yaml")


# --- inflation and paths ----------------------------------------------------------------------------


def test_inflate_lethal_radius_falloff_and_unknown(tmp_path):
    pixels = open_grid(41, 41)
    pixels[20, 20] = 0
    pixels[0, 0] = 205
    grid = load_occupancy(write_grid(tmp_path, pixels, resolution=0.1))
    cost = grid.inflate(0.5, falloff_m=1.0, falloff_cost=3.0)
    assert LETHAL == gridplan.LETHAL
    assert cost[20, 20] == np.inf
    assert cost[20, 25] == np.inf           # clearance 0.45 m < 0.5
    assert np.isfinite(cost[20, 26])        # clearance 0.55 m
    assert cost[20, 26] > cost[20, 30] > cost[20, 35] > cost[20, 37] == cost[20, 40] == 1.0  # 1 by 1.5 m out
    assert cost[0, 0] == np.inf and cost[0, 5] == np.inf  # unknown is lethal, and inflated
    lenient = grid.inflate(0.5, unknown_cost=2.0)
    assert lenient[0, 0] == 1.0 + 2.0 and np.isfinite(lenient[0, 5])
    assert np.isinf(grid.inflate(0.0)).sum() == 2  # radius 0: just the obstacle and the unknown cell
    assert (grid.inflate(0.2) >= 1.0).all()
    with pytest.raises(ValueError, match="radius_m"):
        grid.inflate(-1.0)


def test_plan_path_goes_round_a_wall_and_none_when_walled_off(tmp_path):
    pixels = open_grid(60, 100)   # 10 m x 6 m at 0.1 m
    pixels[10:60, 48:52] = 0      # a wall from the bottom up to 1 m below the top
    grid = load_occupancy(write_grid(tmp_path, pixels, resolution=0.1))
    start, goal = (2.0, 1.0), (8.0, 1.0)
    path = plan_path(grid, start, goal, robot_radius_m=0.3)
    assert path is not None and path.shape[1] == 2
    assert np.allclose(path[0], start) and np.allclose(path[-1], goal)
    straight = math.dist(start, goal)
    over_the_top = 2 * math.dist(start, (5.0, 5.0 + 0.3))  # up past the wall's top, 0.3 m clear, and down
    assert path_length(path) > over_the_top > straight + 4.0
    # Every point along the path keeps the robot's radius from the wall (x 4.8..5.2 m, y 0..5 m).
    dense = np.concatenate([np.linspace(a, b, 20) for a, b in zip(path[:-1], path[1:])])
    near_wall = (np.abs(dense[:, 0] - 5.0) < 0.2 + 0.3) & (dense[:, 1] < 5.0 + 0.3)
    assert not near_wall.any()
    assert plan_path(grid, start, (2.5, 1.0), 0.3) is not None  # the same side: nearly straight
    assert path_length(plan_path(grid, start, (2.5, 1.0), 0.3)) == pytest.approx(0.5, abs=0.15)

    pixels[0:10, 48:52] = 0       # now the wall is closed: no way round
    closed = load_occupancy(write_grid(tmp_path, pixels, name="closed", resolution=0.1))
    assert plan_path(closed, start, goal, 0.3) is None
    assert plan_path(closed, start, (5.0, 2.0), 0.3) is None  # goal inside the wall
    with pytest.raises(ValueError, match="goal .* off the occupancy grid"):
        plan_path(closed, start, (12.0, 1.0), 0.3)


def test_plan_path_leaves_a_start_inside_an_obstacle(tmp_path):
    pixels = open_grid(40, 40)
    pixels[15:25, 15:25] = 0
    grid = load_occupancy(write_grid(tmp_path, pixels, resolution=0.1))
    path = plan_path(grid, (2.0, 2.0), (3.5, 2.0), robot_radius_m=0.3)
    assert path is not None and np.allclose(path[0], (2.0, 2.0)) and np.allclose(path[-1], (3.5, 2.0))


# --- the map file's occupancy key ---------------------------------------------------------------------

MAP = """\
map: t
occupancy: {occupancy}
intersections:
  - {{id: 1, xy: [1, 1]}}
  - {{id: 2, xy: [8, 1]}}
hallways:
  - {{ids: [1, 2], from: 1, to: 2, width: 2}}
"""


def test_map_occupancy_key_is_relative_to_the_map_file(tmp_path):
    sub = tmp_path / "grids"
    sub.mkdir()
    write_grid(sub, open_grid(20, 100), resolution=0.1)
    (tmp_path / "m.yaml").write_text(MAP.format(occupancy="grids/g.yaml"))
    m = load_map(tmp_path / "m.yaml")
    assert m.occupancy_path == tmp_path / "grids" / "g.yaml"
    assert m.occupancy is not None and m.occupancy.shape == (20, 100)
    plain = tmp_path / "plain.yaml"
    plain.write_text("\n".join(s for s in MAP.format(occupancy="-").splitlines() if "occupancy" not in s) + "\n")
    without = load_map(plain)
    assert without.occupancy_path is None and without.occupancy is None
    assert without.hash == m.hash  # the grid is not part of the topology's hash


def test_map_occupancy_key_faults_name_the_line(tmp_path):
    (tmp_path / "m.yaml").write_text(MAP.format(occupancy="missing.yaml"))
    with pytest.raises(MapError, match=r"m\.yaml:2: occupancy: .*missing\.yaml: cannot read occupancy map"):
        load_map(tmp_path / "m.yaml")
    write_grid(tmp_path, open_grid(3, 3), yaw=1.57)
    (tmp_path / "m.yaml").write_text(MAP.format(occupancy="g.yaml"))
    with pytest.raises(MapError, match=r"m\.yaml:2: occupancy: .*origin: yaw must be 0"):
        load_map(tmp_path / "m.yaml")
    (tmp_path / "m.yaml").write_text(MAP.format(occupancy="[1, 2]"))
    with pytest.raises(MapError, match="m.yaml:2: 'occupancy' must be a map_server YAML file name"):
        load_map(tmp_path / "m.yaml")


def test_default_map_loads_no_grid():
    m = load_map(ROOT / "deploy" / "maps" / "default.yaml")
    assert m.occupancy_path is None and "occupancy" not in m.__dict__


# --- the shipped plaza ----------------------------------------------------------------------------------


def test_shipped_plaza_is_the_generated_one_and_small():
    assert (ROOT / "deploy/maps/plaza.pgm").stat().st_size < 100_000
    shipped = cv2.imread(str(ROOT / "deploy/maps/plaza.pgm"), cv2.IMREAD_UNCHANGED)
    assert (shipped == plaza_pixels()).all()
    m = load_map(PLAZA)
    grid = m.occupancy
    assert grid is not None and grid.extent == (-1.0, -1.0, 31.0, 21.0)
    for i in m.intersections.values():  # every gate and the crossing is free floor
        assert grid.cells[tuple(grid.world_to_cell(i.xy))] == FREE


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hallnav.cli", *args], capture_output=True, text=True,
                          timeout=120, cwd=ROOT)


def test_map_check_passes_on_the_plaza():
    done = run_cli("map", "check", str(PLAZA))
    assert done.returncode == 0, done.stderr
    assert "ok: map 'plaza'" in done.stdout and "warning" not in done.stdout


def test_route_on_the_plaza_prints_the_metric_path(tmp_path):
    out = tmp_path / "path.json"
    done = run_cli("route", str(PLAZA), "1", "cafe", "--path-out", str(out))
    assert done.returncode == 0, done.stderr
    assert "place 'cafe' reached along hallway 3" in done.stdout
    line = next(s for s in done.stdout.splitlines() if s.startswith("metric path"))
    length = float(line.split(": ")[1].split(" m")[0])
    waypoints = json.loads(out.read_text())["waypoints"]
    assert f"{len(waypoints)} waypoints" in line
    assert waypoints[0] == [0.0, 10.0] and waypoints[-1] == [26.25, 10.0]
    assert 26.25 < length == pytest.approx(path_length(np.array(waypoints)), abs=0.05)  # round the planters

    back = run_cli("route", str(PLAZA), "1", "fountain_steps", "--at", "0.6")
    assert back.returncode == 0, back.stderr
    assert "turn back in place into hallway 2" in back.stdout
    assert "metric path (9.00, 10.00) -> (4.50, 10.00) m" in back.stdout

    walled = run_cli("route", str(PLAZA), "1", "cafe", "--robot-radius", "4")
    assert walled.returncode == 5 and "no metric path" in walled.stderr
    plain = run_cli("route", str(ROOT / "deploy/maps/default.yaml"), "1", "library", "--path-out", str(out))
    assert plain.returncode == 2 and "has no occupancy grid" in plain.stderr


def test_map_render_path_writes_a_figure_and_the_grid_background(tmp_path):
    figure = tmp_path / "path.png"
    done = run_cli("map", "render", str(PLAZA), "-o", str(figure), "--path", "0,10", "26,10", "--scale", "10")
    assert done.returncode == 0, done.stderr
    assert figure.stat().st_size > 0
    image = cv2.imread(str(figure))
    assert image is not None and image.shape[1] == 32 * 10 + 2 * 20
    for colour in ((45, 45, 45), (170, 200, 250), (200, 80, 20)):  # obstacles, inflated area, the path
        assert (image == colour).all(axis=2).any(), colour

    background = tmp_path / "map.png"
    assert run_cli("map", "render", str(PLAZA), "-o", str(background)).returncode == 0
    drawn = cv2.imread(str(background))
    assert drawn is not None and (drawn == (45, 45, 45)).all(axis=2).sum() > 1000  # the grid's obstacles

    nowhere = run_cli("map", "render", str(PLAZA), "-o", str(tmp_path / "none.png"), "--path", "0,10", "8,10")
    assert nowhere.returncode == 5 and "no path" in nowhere.stderr and (tmp_path / "none.png").stat().st_size > 0
    bad = run_cli("map", "render", str(PLAZA), "-o", str(figure), "--path", "0,10", "east")
    assert bad.returncode == 2 and "expected a point x,y in metres" in bad.stderr
    plain = run_cli("map", "render", str(ROOT / "deploy/maps/default.yaml"), "-o", str(figure), "--path", "0,0", "1,1")
    assert plain.returncode == 2 and "has no occupancy grid" in plain.stderr
    helped = run_cli("map", "render", "--help")
    assert "--path START GOAL" in helped.stdout and "Fig. 8" in helped.stdout

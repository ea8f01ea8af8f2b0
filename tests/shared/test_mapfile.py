"""The map loader: the default map's promises, and one clear line per kind of fault."""

from __future__ import annotations

import subprocess
import sys

import pytest

from hallnav.shared.mapfile import MapError, classify_turn, load_map

GOOD = """\
map: t
intersections:
  - {id: 1, xy: [0, 0]}
  - {id: 2, xy: [10, 0]}
  - {id: 3, xy: [10, 10]}
hallways:
  - {ids: [1, 2], from: 1, to: 2, width: 3}
  - {ids: [3, 4], from: 2, to: 3, width: 3}
places:
  - {name: door, hallway: 3, at: 0.5}
"""


def write(tmp_path, text):
    p = tmp_path / "m.yaml"
    p.write_text(text)
    return p


def test_default_map_promises(default_map_path):
    m = load_map(default_map_path)
    assert len(m.hallways) == 15 and len(m.directed) == 30
    assert sorted(m.directed) == list(range(1, 31))
    assert any(h.via for h in m.hallways), "needs a curved hallway"
    assert len(m.hallways) - len(m.intersections) + 1 >= 1, "needs a loop"
    assert len(m.places) >= 3
    assert m.hash == load_map(default_map_path).hash and len(m.hash) == 8


def test_geometry_and_turns(tmp_path):
    m = load_map(write(tmp_path, GOOD))
    assert m.directed[1].length == pytest.approx(10.0)
    assert m.turn_between(1, 3) == "left"
    assert m.turn_between(4, 2) == "right"
    assert m.turn_between(1, 2) == "back"
    assert m.resolve("door") == (3, 0.5) and m.resolve("4") == (4, None)
    s, lateral = m.directed[1].project((4.0, 1.0))
    assert s == pytest.approx(4.0) and lateral == pytest.approx(1.0)
    assert classify_turn(0.0, 0.1) == "straight"


@pytest.mark.parametrize("old,new,expect", [
    ("- {ids: [3, 4], from: 2, to: 3, width: 3}", "- {ids: [3, 4], from: 2, to: 9, width: 3}",
     ":8: hallway 3/4 names unknown intersection 9"),
    ("ids: [3, 4]", "ids: [3, 1]", ":8: directed hallway id 1 is used twice"),
    ("ids: [3, 4]", "ids: [3, 64]", ":8: hallway id 64 out of range 1..63"),
    ("- {id: 3, xy: [10, 10]}", "- {id: 2, xy: [10, 10]}", ":5: duplicate intersection id 2"),
    ("width: 3}\nplaces", "width: -1}\nplaces", ":8: hallway width -1.0 m out of range"),
    ("hallway: 3, at: 0.5", "hallway: 9, at: 0.5", ":10: place 'door' names unknown hallway 9"),
    ("hallway: 3, at: 0.5", "hallway: 3, at: 1.5", ":10: place 'door': 'at' must be a fraction"),
    ("{ids: [1, 2], from: 1, to: 2, width: 3}", "{ids: [1, 2], from: 1, to: 2, widht: 3}", ":7: unknown key 'widht'"),
])
def test_faults_name_the_line(tmp_path, old, new, expect):
    assert old in GOOD
    with pytest.raises(MapError) as err:
        load_map(write(tmp_path, GOOD.replace(old, new)))
    assert expect in str(err.value)
    assert "\n" not in str(err.value)


def test_unreachable_hallway(tmp_path):
    text = GOOD.replace("places:", "  - {ids: [5, 6], from: 4, to: 5, width: 3}\nplaces:").replace(
        "  - {id: 3, xy: [10, 10]}", "  - {id: 3, xy: [10, 10]}\n  - {id: 4, xy: [30, 0]}\n  - {id: 5, xy: [40, 0]}")
    with pytest.raises(MapError, match="hallway 5/6 is unreachable"):
        load_map(write(tmp_path, text))


def test_bad_yaml_and_missing_file(tmp_path):
    with pytest.raises(MapError, match=r"m.yaml:\d+: not valid YAML"):
        load_map(write(tmp_path, "map: [unclosed\n"))
    with pytest.raises(MapError, match="cannot read map file"):
        load_map(tmp_path / "nope.yaml")


def test_cli_check_and_render(tmp_path, default_map_path):
    ok = subprocess.run([sys.executable, "-m", "hallnav.cli", "map", "check", str(default_map_path)],
                        capture_output=True, text=True)
    assert ok.returncode == 0 and "30 directed IDs" in ok.stdout
    bad = write(tmp_path, GOOD.replace("ids: [3, 4]", "ids: [3, 1]"))
    fail = subprocess.run([sys.executable, "-m", "hallnav.cli", "map", "check", str(bad)],
                          capture_output=True, text=True)
    assert fail.returncode == 1 and fail.stderr.count("\n") == 1 and "used twice" in fail.stderr
    out = tmp_path / "map.png"
    drawn = subprocess.run([sys.executable, "-m", "hallnav.cli", "map", "render", str(default_map_path),
                            "-o", str(out)], capture_output=True, text=True)
    assert drawn.returncode == 0, drawn.stderr
    import cv2
    image = cv2.imread(str(out))
    assert image is not None and image.shape[0] > 300 and image.shape[1] > 600

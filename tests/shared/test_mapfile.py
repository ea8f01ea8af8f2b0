"""The map loader: the default map's promises, and one clear line per kind of fault."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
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


FORK = """\
map: fork
intersections:
  - {id: 1, xy: [0, 0]}
  - {id: 2, xy: [10, 0]}
  - {id: 3, xy: [20, 5]}
  - {id: 4, xy: [20, -5]}
  - {id: 5, xy: [10, 10]}
hallways:
  - {ids: [1, 2], from: 1, to: 2, width: 3}
  - {ids: [3, 4], from: 2, to: 3, width: 3}
  - {ids: [5, 6], from: 2, to: 4, width: 3}
  - {ids: [7, 8], from: 2, to: 5, width: 3}
"""


def test_turn_collisions_name_the_junction_and_exits(tmp_path, default_map_path):
    from hallnav.shared.mapfile import turn_collisions

    fork = tmp_path / "fork.yaml"
    fork.write_text(FORK)
    warnings = turn_collisions(load_map(fork))
    # From 1 (heading east) both arms of the fork are within 45 degrees of straight on. Coming back
    # down the lower arm (6), exit 3 is 127 and exit 7 63 degrees to the right; coming south from 5 (8),
    # both arms are left turns. From 4 (the upper arm) every exit has its own class.
    assert warnings[0] == ("intersection 2: from hallway 1, exits 3 (+27 deg) and 5 (-27 deg) are both 'straight'; "
                           "the edge steers by each exit's heading, so routes still work, but the turn name "
                           "alone does not tell them apart")
    assert [w.split(" are ")[0] for w in warnings[1:]] == [
        "intersection 2: from hallway 6, exits 3 (-127 deg) and 7 (-63 deg)",
        "intersection 2: from hallway 8, exits 3 (+117 deg) and 5 (+63 deg)"]
    assert turn_collisions(load_map(write(tmp_path, GOOD))) == []
    assert turn_collisions(load_map(default_map_path)) == []  # the shipped map's turn names are unambiguous
    out = subprocess.run([sys.executable, "-m", "hallnav.cli", "map", "check", str(fork)],
                         capture_output=True, text=True)
    assert out.returncode == 0 and ": ok: map 'fork'" in out.stdout
    assert [line for line in out.stdout.splitlines() if "warning" in line] == [f"  warning: {w}" for w in warnings]


def test_turn_collisions_on_a_generated_fork(tmp_path):
    from hallnav.shared.mapfile import turn_angle_deg, turn_collisions
    from hallnav.shared.mapgen import generate_yaml

    for seed in range(20):
        m = load_map(write(tmp_path, generate_yaml(seed)))
        forks = [w for w in turn_collisions(m) if "'straight'" in w]
        if forks:
            break
    else:
        pytest.fail("no generated map in 20 seeds has two exits within 45 degrees of straight")
    # Read the junction back from the warning and check it against the geometry.
    here = int(forks[0].split("from hallway ")[1].split(",")[0])
    exits = [int(part.split(" (")[0]) for part in forks[0].split("exits ")[1].split(" are ")[0].split(" and ")]
    assert len(exits) >= 2 and all(m.turn_between(here, e) == "straight" for e in exits)
    assert all(abs(turn_angle_deg(m, here, e)) < 45.0 for e in exits)
    assert f"intersection {m.directed[here].end}:" in forks[0]


# --- paper B's positioning additions: blocks and access points ----------------------------------------------------
def test_blocks_cut_every_directed_hallway_into_about_block_length(default_map_path):
    m = load_map(default_map_path)
    for hid, d in m.directed.items():
        sizes = np.diff(m.block_bounds(hid))
        assert sizes.sum() == pytest.approx(d.length)
        if d.length > 3.0:
            assert np.all((sizes > 0.9) & (sizes < 1.35)), (hid, sizes)   # paper B: 100-120 cm
    assert len(m.blocks) == len(set(m.blocks)) > 100
    for s in (0.0, 0.3, 5.0, m.directed[3].length):
        block = m.block_at(3, s)
        hid, centre = m.block_centre(block)
        assert hid == 3 and abs(centre - min(s, m.directed[3].length)) <= 0.6


def test_explicit_blocks_and_access_points_load_and_leave_the_hash(tmp_path):
    plain = load_map(write(tmp_path, GOOD))
    m = load_map(write(tmp_path, GOOD + "blocks:\n  length: 2.5\n  cuts: [{hallway: 3, at: [3.0, 7.0]}]\n"
                       "access_points:\n  - {id: ap1, xy: [5, 2], tx_power_dbm: 18}\n  - {id: ap2, xy: [9, 9]}\n"))
    assert list(m.block_bounds(3)) == [0.0, 3.0, 7.0, 10.0]
    assert list(m.block_bounds(1)) == pytest.approx([0.0, 2.5, 5.0, 7.5, 10.0])
    assert [(a.id, a.xy, a.tx_power_dbm) for a in m.access_points] == [("ap1", (5.0, 2.0), 18.0),
                                                                        ("ap2", (9.0, 9.0), 20.0)]
    assert m.hash == plain.hash                      # the topology a network was trained on is the same
    d = m.to_dict()
    assert d["blocks"]["cuts"] == [{"hallway": 3, "at": [3.0, 7.0]}] and len(d["access_points"]) == 2
    assert "blocks" not in plain.to_dict() and "access_points" not in plain.to_dict()


@pytest.mark.parametrize("extra, expect", [
    ("blocks:\n  length: 0.1\n", "blocks length 0.1 m out of range"),
    ("blocks:\n  cuts: [{hallway: 9, at: [1.0]}]\n", "unknown hallway 9"),
    ("blocks:\n  cuts: [{hallway: 3, at: [7.0, 3.0]}]\n", "must rise strictly inside"),
    ("blocks:\n  cuts: [{hallway: 3, at: [12.0]}]\n", "must rise strictly inside"),
    ("blocks:\n  size: 1\n", "unknown key 'size' in blocks"),
    ("access_points:\n  - {id: a, xy: [0, 0]}\n  - {id: a, xy: [1, 0]}\n", "duplicate access point 'a'"),
    ("access_points:\n  - {id: a, xy: [0, 0], tx_power_dbm: 90}\n", "tx_power_dbm 90.0 out of range"),
    ("access_points:\n  - {xy: [0, 0]}\n", "access point is missing 'id'"),
])
def test_bad_blocks_and_access_points_name_the_fault(tmp_path, extra, expect):
    with pytest.raises(MapError, match=expect):
        load_map(write(tmp_path, GOOD + extra))

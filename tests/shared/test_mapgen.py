"""Random campus maps: valid, reproducible, with the junctions, widths and curves the simulator needs.

The geometry is checked here with helpers of this file, not the generator's own:
sampled distances between hallways and a plain orientation test for crossings.
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from hallnav.shared.contract import MAX_HALLWAY_ID
from hallnav.shared.mapfile import load_map, turn_collisions
from hallnav.shared.mapgen import MapGenError, generate_map, generate_yaml

SEEDS = range(25)


@pytest.fixture(scope="module")
def maps(tmp_path_factory):
    folder = tmp_path_factory.mktemp("campus")
    out = {}
    for seed in SEEDS:
        path = folder / f"campus{seed}.yaml"
        path.write_text(generate_yaml(seed))
        out[seed] = load_map(path)
    return out


def _crosses(a, b, c, d) -> bool:
    def side(p, q, r):
        return np.sign((q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]))

    return side(a, b, c) * side(a, b, d) < 0 and side(c, d, a) * side(c, d, b) < 0


def _samples(poly: np.ndarray, step: float = 0.2) -> np.ndarray:
    pts = [poly[0]]
    for a, b in zip(poly[:-1], poly[1:]):
        k = max(1, int(math.ceil(np.hypot(*(b - a)) / step)))
        pts += [a + (b - a) * t / k for t in range(1, k + 1)]
    return np.array(pts)


def _distance(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    a, d = poly[:-1][None], (poly[1:] - poly[:-1])[None]
    t = np.clip(np.sum((points[:, None] - a) * d, -1) / np.sum(d * d, -1), 0, 1)
    return np.min(np.linalg.norm(points[:, None] - (a + t[..., None] * d), axis=-1), axis=1)


def test_same_seed_same_bytes_and_seeds_differ():
    assert generate_yaml(11) == generate_yaml(11)
    assert generate_yaml(11, hallways=20) == generate_yaml(11, hallways=20)
    assert len({generate_yaml(seed) for seed in range(6)}) == 6


def test_maps_are_valid_and_varied(maps):
    for seed, m in maps.items():
        assert 10 <= len(m.hallways) <= 20, seed
        assert max(m.directed) <= MAX_HALLWAY_ID and min(m.directed) >= 1
        widths = [h.width for h in m.hallways]
        assert min(widths) >= 1.8 and max(widths) <= 3.6, seed
        assert sum(w >= 3.0 for w in widths) >= 2, f"seed {seed}: furniture needs hallways >= 3.0 m"
        lengths = [m.directed[h.ids[0]].length for h in m.hallways]
        assert 8.0 <= min(lengths) and max(lengths) <= 31.0, (seed, min(lengths), max(lengths))
        assert len(m.hallways) - len(m.intersections) + 1 >= 1, f"seed {seed}: no loop"
        assert any(h.via for h in m.hallways), f"seed {seed}: no curved hallway"
        assert 2 <= len(m.places) <= 5
    dead_ends = [sum(m.degree(i) == 1 for i in m.intersections) for m in maps.values()]
    assert min(dead_ends) >= 1
    # Not a plain grid: many junction turns are well off a multiple of 90 degrees.
    off = [abs(math.remainder(m.directed[b].start_heading - m.directed[a].end_heading, math.pi / 2))
           for m in maps.values() for a in m.directed for b, turn in m.successors(a) if turn != "back"]
    assert np.mean(np.degrees(off) > 15.0) > 0.1


def test_hallways_never_cross_nor_come_too_close(maps):
    for seed, m in maps.items():
        polys = [m.directed[h.ids[0]].polyline for h in m.hallways]
        for i, hi in enumerate(m.hallways):
            segs = list(zip(polys[i][:-1], polys[i][1:]))
            assert not any(_crosses(*segs[a], *segs[b]) for a in range(len(segs)) for b in range(a + 2, len(segs)))
            for j in range(i + 1, len(m.hallways)):
                hj = m.hallways[j]
                shared = {hi.start, hi.end} & {hj.start, hj.end}
                others = list(zip(polys[j][:-1], polys[j][1:]))
                if not shared:
                    assert not any(_crosses(*s, *t) for s in segs for t in others), (seed, hi.ids, hj.ids)
                    gap = _distance(_samples(polys[i]), polys[j]).min()
                    assert gap >= (hi.width + hj.width) / 2 + 1.0 - 0.05, (seed, hi.ids, hj.ids, gap)
                else:
                    # Meeting at an intersection: apart again once clear of its square.
                    iid = shared.pop()
                    node = np.array(m.intersections[iid].xy)
                    pts = _samples(polys[i])
                    far = pts[np.hypot(*(pts - node).T) > m.intersection_radius(iid) + 6.5]
                    if len(far):
                        assert _distance(far, polys[j]).min() >= (hi.width + hj.width) / 2, (seed, hi.ids, hj.ids)
            for iid, inter in m.intersections.items():
                if iid not in (hi.start, hi.end):
                    assert _distance(np.array([inter.xy]), polys[i])[0] > m.intersection_radius(iid) + hi.width / 2


def test_some_junctions_have_two_ways_straight_on(maps):
    straight = [seed for seed, m in maps.items() if any("'straight'" in w for w in turn_collisions(m))]
    assert len(straight) >= 3, "the generator must make forks where two exits are within 45 degrees of straight"


def test_hallway_count_option_and_bad_options():
    assert len(generate_map(5, hallways=2)["hallways"]) == 2
    big = generate_map(5, hallways=31)
    assert len(big["hallways"]) == 31 and max(max(h["ids"]) for h in big["hallways"]) == 62
    for bad in (1, 32, True):
        with pytest.raises(MapGenError, match="--hallways must be an integer 2..31"):
            generate_map(0, hallways=bad)
    with pytest.raises(MapGenError, match="--seed must be a non-negative integer"):
        generate_map(-3)


def test_cli_generate_writes_a_map_that_check_accepts(tmp_path):
    out = tmp_path / "campus.yaml"
    cmd = [sys.executable, "-m", "hallnav.cli", "map"]
    made = subprocess.run([*cmd, "generate", "--seed", "4", "-o", str(out)], capture_output=True, text=True)
    assert made.returncode == 0, made.stderr
    assert "campus-4" in made.stdout and out.read_text() == generate_yaml(4)
    piped = subprocess.run([*cmd, "generate", "--seed", "4"], capture_output=True, text=True)
    assert piped.stdout == out.read_text()
    checked = subprocess.run([*cmd, "check", str(out)], capture_output=True, text=True)
    assert checked.returncode == 0 and ": ok: map 'campus-4'" in checked.stdout
    manual = subprocess.run([*cmd, "generate", "--help"], capture_output=True, text=True)
    assert "jittered grid" in manual.stdout and "--hallways N" in manual.stdout
    assert "hallnav map generate --seed 7 -o campus7.yaml" in manual.stdout
    bad = subprocess.run([*cmd, "generate", "--seed", "1", "--hallways", "40"], capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "--hallways" in bad.stderr

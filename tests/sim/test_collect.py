"""Simulated data collection (hallnav/sim/collect.py) and `hallnav dataset generate`."""

from __future__ import annotations

import json
import math
from collections import Counter

import numpy as np
import pytest

from hallnav.cli import main
from hallnav.shared.dataset_check import check_dataset
from hallnav.shared.dataset_reader import read_dataset
from hallnav.shared.mapfile import load_map
from hallnav.sim.collect import (
    APPROACH_AFTER_M,
    APPROACH_BEFORE_M,
    ROBOT_RADIUS_M,
    FrameMaker,
    generate,
    marker_s,
    plan_samples,
)
from hallnav.sim.world import World


def test_plan_balances_hallways_and_stays_in_the_walkway(default_map_path):
    m = load_map(default_map_path)
    specs = plan_samples(m, 300, seed=4, pedestrians_share=0.4, approach_share=0.3)
    per = Counter(s.hallway for s in specs)
    assert set(per) == set(m.directed) and max(per.values()) - min(per.values()) == 0  # 300 = 10 x 30
    assert sum(s.pedestrians for s in specs) == pytest.approx(120, abs=15)
    assert sum(s.zone == "approach" for s in specs) == pytest.approx(90, abs=15)
    for s in specs:
        d = m.directed[s.hallway]
        assert abs(s.heading_offset_deg) <= 30.0
        assert abs(s.lateral) <= d.width / 2 - ROBOT_RADIUS_M + 1e-9
        front = s.s + ROBOT_RADIUS_M - marker_s(m, s.hallway)
        if s.zone == "approach":
            assert -APPROACH_BEFORE_M - 1e-9 <= front <= APPROACH_AFTER_M + 1e-9
        else:
            assert m.intersection_radius(d.start) + ROBOT_RADIUS_M <= s.s and front <= 1e-9
    assert plan_samples(m, 50, seed=4) == plan_samples(m, 50, seed=4)
    assert plan_samples(m, 50, seed=4) != plan_samples(m, 50, seed=5)
    assert len({s.seed for s in specs}) == len(specs)  # every frame has its own random stream


def test_plan_gives_the_intersection_task_both_classes_and_the_buffer(small_map_path):
    m = load_map(small_map_path)
    world = World.from_map(m, seed=0)
    flags = Counter()
    for s in plan_samples(m, 240, seed=1):
        d = m.directed[s.hallway]
        p, a = d.point_at(s.s), d.heading_at(s.s)
        pose = (p[0] - math.sin(a) * s.lateral, p[1] + math.cos(a) * s.lateral, a + math.radians(s.heading_offset_deg))
        info = world.locate(pose)
        flags[info.intersection] += 1
        if s.zone == "hallway":
            assert info.hallway == s.hallway  # the uniform part never leaves its hallway
    assert flags[1] >= 0.08 * 240 and flags[0] >= 0.6 * 240 and flags[None] >= 0.04 * 240


def test_generate_is_deterministic_and_worker_independent(tmp_path, small_map_path, monkeypatch):
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    a, _ = generate(small_map_path, tmp_path / "a", 10, seed=5, pedestrians_share=0.5, progress=False)
    b, _ = generate(small_map_path, tmp_path / "b", 10, seed=5, pedestrians_share=0.5, workers=2, progress=False)
    c, _ = generate(small_map_path, tmp_path / "c", 10, seed=6, pedestrians_share=0.5, progress=False)
    for name in ("manifest.json", "labels.jsonl"):
        assert (a / name).read_bytes() == (b / name).read_bytes()
    images = sorted(p.name for p in (a / "images").iterdir())
    assert images == [f"{i:06d}.jpg" for i in range(10)]
    for name in images:
        assert (a / "images" / name).read_bytes() == (b / "images" / name).read_bytes()
    assert (a / "labels.jsonl").read_bytes() != (c / "labels.jsonl").read_bytes()

    ds = read_dataset(a)
    assert ds.manifest["source"] == "sim" and ds.manifest["seed"] == 5 and ds.manifest["map"] == "small"
    assert ds.manifest["created"] == "2023-11-14T22:13:20Z"
    with_peds = [r for r in ds.records if r["meta"]["pedestrians"] > 0]
    assert 3 <= len(with_peds) <= 7
    m = load_map(small_map_path)
    for r in ds.records:
        assert r["driveable"] is not None and len(r["driveable"]) == 64
        assert set(r["pose"]) == {"x", "y", "theta", "hallway", "along_m", "block"} and "lighting" in r["meta"]
        # paper B's positioning label: the block of the hallway the frame is labelled with, at the robot's place
        p = r["pose"]
        hid, centre = m.block_centre(p["block"])
        assert hid == p["hallway"] == (r["hallway"] or hid)
        bounds = m.block_bounds(hid)
        assert abs(centre - p["along_m"]) <= np.max(np.diff(bounds)) / 2 + 1e-3
        s, lateral = m.directed[hid].project(np.array([p["x"], p["y"]]))
        assert s == pytest.approx(p["along_m"], abs=0.05) and abs(lateral) < m.directed[hid].width / 2
    check_dataset(a)


def test_pedestrians_stand_in_front_and_cut_the_boundary(small_map_path):
    from dataclasses import replace

    fm = FrameMaker(small_map_path, seed=0)
    specs = [s for s in plan_samples(fm.map, 16, seed=3, pedestrians_share=1.0)][:4]
    cut = 0
    for spec in specs:
        _, with_peds, meta, pose = fm.make(spec)
        _, without, meta0, pose0 = fm.make(replace(spec, pedestrians=False))
        assert pose == pose0 and meta["pedestrians"] >= 1 and meta0["pedestrians"] == 0
        a, b = np.array(with_peds["driveable"]), np.array(without["driveable"])
        assert np.all(a <= b + 1e-6)        # obstacles only ever take driveable space away
        cut += bool(np.any(a < b - 0.02))    # ... and the near one is in view, occluding
    assert cut >= 3


def test_generate_command_and_bad_arguments(tmp_path, small_map_path, capsys):
    out = tmp_path / "ds"
    assert main(["dataset", "generate", "--map", str(small_map_path), "--n", "4", "--seed", "1",
                 "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "4/4" in captured.err and "frames/s" in captured.err and "eta" in captured.err
    assert f"wrote 4 frames to {out}" in captured.out
    assert len(read_dataset(out)) == 4

    def one_line_error(argv, expected, code):
        assert main(argv) == code
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1, err
        assert expected in err

    base = ["dataset", "generate", "--map", str(small_map_path), "--out", str(tmp_path / "x")]
    one_line_error(base + ["--n", "0"], "--n must be >= 1, got 0", 2)
    one_line_error(base + ["--n", "3", "--pedestrians-share", "1.5"], "--pedestrians-share must be in 0..1", 2)
    one_line_error(base + ["--n", "3", "--workers", "0"], "--workers must be >= 1", 2)
    one_line_error(["dataset", "generate", "--map", str(tmp_path / "nope.yaml"), "--n", "3", "--out",
                    str(tmp_path / "y")], "nope.yaml: cannot read map file", 1)
    one_line_error(["dataset", "generate", "--map", str(small_map_path), "--n", "3", "--out", str(out)],
                   "already exists (remove it or pass --overwrite)", 1)
    assert not (tmp_path / "x").exists() and not (tmp_path / "x.partial").exists()


def test_check_command_reports_and_rejects(tmp_path, small_map_path, capsys):
    out, _ = generate(small_map_path, tmp_path / "ds", 6, seed=2, progress=False)
    assert main(["dataset", "check", str(out)]) == 0
    text = capsys.readouterr().out
    assert "dataset: 6 frames, source sim, map small" in text and "hallway frames" in text
    assert "intersection:" in text and f"ok: {out} is a valid dataset" in text

    lines = (out / "labels.jsonl").read_text().splitlines()
    rec = json.loads(lines[4])
    rec["driveable"][10] = 1.7
    lines[4] = json.dumps(rec)
    (out / "labels.jsonl").write_text("\n".join(lines) + "\n")
    assert main(["dataset", "check", str(out)]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "labels.jsonl:5: field 'driveable'[10] is 1.7, expected a float 0..1" in err

    assert main(["dataset", "check", str(tmp_path / "missing")]) == 1
    assert "dataset folder not found" in capsys.readouterr().err


def test_check_against_a_map(tmp_path, small_map_path, default_map_path, capsys):
    out, _ = generate(small_map_path, tmp_path / "ds", 3, seed=2, progress=False)
    assert main(["dataset", "check", "--map", str(small_map_path), str(out)]) == 0
    capsys.readouterr()
    assert main(["dataset", "check", "--map", str(default_map_path), str(out)]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "made for map 'small'" in err and "not 'cs-building'" in err


def test_plan_rejects_bad_shares(small_map_path):
    m = load_map(small_map_path)
    with pytest.raises(ValueError, match="pedestrians share must be in 0..1"):
        plan_samples(m, 5, 0, pedestrians_share=-0.1)
    with pytest.raises(ValueError, match="--n must be >= 1"):
        plan_samples(m, 0, 0)
    assert np.isfinite([s.s for s in plan_samples(m, 16, 0)]).all()

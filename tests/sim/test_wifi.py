"""Simulated WiFi (hallnav/sim/wifi.py): path loss, walls, shadowing, scans, walks and the dataset command."""

from __future__ import annotations

import numpy as np
import pytest

from hallnav.cli import main
from hallnav.edge.wifi import read_windows
from hallnav.shared.mapfile import AccessPoint, load_map, parse_map
from hallnav.sim.wifi import PRESETS, RssiField, RssiModel, ScanConfig, Walls, WifiScanner, make_windows, walk

QUIET = RssiModel(shadow_sigma_db=0.0, noise_sigma_db=0.0, miss_prob=0.0)


def open_walls(size_m: float = 100.0, res: float = 0.1) -> Walls:
    n = int(size_m / res) + 1
    return Walls(np.ones((n, n), bool), (0.0, 0.0), res)


def walled(res: float = 0.1) -> Walls:
    """100 x 100 m of open ground with one 10 m thick building across x = 40..50 (y = 20..80)."""
    w = open_walls(res=res)
    w.open[int(20 / res):int(80 / res), int(40 / res):int(50 / res)] = False
    return w


AP = AccessPoint("ap", (20.0, 50.0), 20.0)


def test_path_loss_falls_with_distance_by_the_exponent():
    f = RssiField(QUIET, [AP], open_walls())
    d = np.array([1.0, 2.0, 5.0, 10.0, 30.0, 70.0])
    rssi = f.mean_dbm(np.stack([20.0 + d, np.full_like(d, 50.0)], 1))[:, 0]
    assert np.all(np.diff(rssi) < 0)
    assert rssi[0] == pytest.approx(20.0 - 40.0)  # tx power minus the 1 m reference loss
    assert rssi[3] - rssi[1] == pytest.approx(-30.0 * np.log10(5.0), abs=1e-6)  # n = 3: 30 dB per decade


def test_walls_attenuate_by_crossings_and_thickness():
    m = RssiModel(shadow_sigma_db=0.0, noise_sigma_db=0.0)
    walls = walled()
    behind, beside = (60.0, 50.0), (20.0, 90.0)  # both 40 m from the AP; only one behind the building
    crossed, inside = walls.crossings(AP.xy, np.array([behind, beside, (45.0, 50.0)]))
    assert crossed.tolist() == [2, 0, 1]  # through it, past it, into it
    assert inside[0] == pytest.approx(10.0, abs=0.2) and inside[1] == 0.0
    f = RssiField(m, [AP], walls)
    loss = f.wall_loss_db(np.array([behind, beside]))[:, 0]
    assert loss[0] == pytest.approx(2 * 5.0 + 10.0 * 0.5, abs=0.3) and loss[1] == pytest.approx(0.0)
    rssi = f.mean_dbm(np.array([behind, beside]))[:, 0]
    assert rssi[1] - rssi[0] == pytest.approx(15.0, abs=0.3)


def test_a_ray_grazing_a_wall_counts_its_crossings_not_the_raster_stairs():
    walls = walled(res=0.025)
    # From just outside the building's west face, nearly parallel to it: at most in and out once.
    crossed, _ = walls.crossings((39.99, 21.0), np.array([[40.05, 79.0]]))
    assert crossed[0] <= 2


def test_shadowing_is_correlated_nearby_and_independent_far_apart():
    m = RssiModel(noise_sigma_db=0.0)
    aps = [AccessPoint(f"ap{i}", (50.0, 50.0), 20.0) for i in range(4)]
    f = RssiField(m, aps, open_walls(200.0, 0.5))
    rng = np.random.default_rng(0)
    p = rng.uniform(20.0, 150.0, (2000, 2))
    angle = rng.uniform(0, 2 * np.pi, 2000)
    unit = np.stack([np.cos(angle), np.sin(angle)], 1)
    here = f.shadow_db(p).ravel()
    near = f.shadow_db(p + 1.0 * unit).ravel()
    far = f.shadow_db(p + 30.0 * unit).ravel()
    assert 3.0 < here.std() < 5.0  # sigma 4 dB
    assert np.corrcoef(here, near)[0, 1] > 0.85  # 1 m apart: exp(-1/25) ~ 0.96
    assert abs(np.corrcoef(here, far)[0, 1]) < 0.15  # 30 m apart: independent
    at_corr = np.corrcoef(here, f.shadow_db(p + 5.0 * unit).ravel())[0, 1]
    assert 0.2 < at_corr < 0.55  # 1/e at the correlation distance


def test_same_seed_same_building_other_seed_another():
    walls = walled(res=0.25)
    pts = np.array([[30.0, 30.0], [70.0, 60.0], [10.0, 90.0]])
    a = RssiField(RssiModel(), [AP], walls, seed=3).mean_dbm(pts)
    b = RssiField(RssiModel(), [AP], walls, seed=3).mean_dbm(pts)
    c = RssiField(RssiModel(), [AP], walls, seed=4).mean_dbm(pts)
    assert np.array_equal(a, b) and not np.allclose(a, c)
    s1 = RssiField(RssiModel(), [AP], walls, seed=3).sample(pts, np.random.default_rng(7))
    s2 = RssiField(RssiModel(), [AP], walls, seed=3).sample(pts, np.random.default_rng(7))
    assert np.array_equal(s1, s2, equal_nan=True)


def test_a_scan_is_whole_dbm_noisy_and_missing_below_the_floor():
    f = RssiField(RssiModel(shadow_sigma_db=0.0), [AP], open_walls())
    rng = np.random.default_rng(1)
    near = f.sample(np.tile([[25.0, 50.0]], (4000, 1)), rng)[:, 0]
    seen = near[np.isfinite(near)]
    assert np.array_equal(seen, np.rint(seen))
    assert seen.std() == pytest.approx(2.0, abs=0.2)
    assert np.isnan(near).mean() == pytest.approx(0.02, abs=0.01)  # missed beacons
    far = f.sample(np.array([[99.0, 99.0]] * 50), rng)[:, 0]  # 20 - 40 - 30 log10(92) = -79 dBm ... seen
    assert np.isfinite(far).mean() > 0.9
    quiet = RssiField(RssiModel(shadow_sigma_db=0.0, ref_loss_db=70.0), [AP], open_walls())
    gone = quiet.sample(np.array([[99.0, 99.0]] * 50), rng)[:, 0]  # -109 dBm: below the -95 floor
    assert np.isnan(gone).all()


def test_scans_come_at_a_real_linux_rate_and_the_paper_preset_is_faster():
    f = RssiField(QUIET, [AP], open_walls())
    rng = np.random.default_rng(0)
    t = WifiScanner(f).scan_times(rng, 200)
    gaps = np.diff(t)
    assert gaps.mean() == pytest.approx(2.0, abs=0.02) and gaps.min() > 1.5 and gaps.max() < 2.5
    paper = PRESETS["paper"]
    assert paper.window == 256 and paper.period_s == 0.1
    assert WifiScanner(f, paper).scan_times(rng)[-1] == pytest.approx(25.5, abs=0.05)
    with pytest.raises(ValueError, match="jitter"):
        ScanConfig(period_s=0.1, jitter_s=0.2)


SMALL = {
    "map": "wifi-small",
    "intersections": [{"id": 1, "xy": [0.0, 0.0]}, {"id": 2, "xy": [20.0, 0.0]}, {"id": 3, "xy": [20.0, 14.0]},
                      {"id": 4, "xy": [0.0, 14.0]}],
    "hallways": [{"ids": [1, 2], "from": 1, "to": 2, "width": 3.0}, {"ids": [3, 4], "from": 2, "to": 3, "width": 3.0},
                 {"ids": [5, 6], "from": 3, "to": 4, "width": 2.5}, {"ids": [7, 8], "from": 4, "to": 1, "width": 3.0}],
    "access_points": [{"id": "a", "xy": [10.0, 7.0], "tx_power_dbm": 20.0},
                      {"id": "b", "xy": [0.0, 20.0], "tx_power_dbm": 18.0}],
}


def test_walks_stay_on_the_hallways_at_walking_speed():
    m = parse_map(SMALL)
    rng = np.random.default_rng(5)
    times = np.arange(0.0, 60.0, 2.0)
    for _ in range(20):
        xy, hall, along = walk(m, rng, times)
        steps = np.hypot(*np.diff(xy, axis=0).T)
        assert steps.max() < 1.2 * 2.0 + 0.3 and steps.sum() > 0.8 * 58 * 0.9
        for p, h, s in zip(xy, hall, along):
            d = m.directed[int(h)]
            s_proj, lateral = d.project(p)
            assert abs(lateral) <= d.width / 2 + 1e-6
            assert abs(s_proj - s) < 0.5 or min(s, d.length - s) < 2.5  # near an intersection centre either way
    still, _, _ = walk(m, rng, times, moving=False)
    assert np.ptp(still, axis=0).max() == 0.0


def test_windows_carry_the_truth_at_their_last_scan():
    m = parse_map(SMALL)
    f = RssiField(RssiModel(), m.access_points, open_walls(60.0, 0.25), seed=0)
    w = make_windows(m, f, 30, seed=2)
    assert w.rssi_dbm.shape == (30, 2, 8) and w.t_s.shape == (30, 8)
    assert np.all(w.t_s[:, -1] == 0.0) and np.all(np.diff(w.t_s, axis=1) > 1.5)
    for i in range(len(w)):
        x, y = m.directed[int(w.hallway[i])].point_at(float(w.along_m[i]))
        assert np.hypot(x - w.xy[i, 0], y - w.xy[i, 1]) <= 1.5  # at most the lateral offset
        assert m.block_at(int(w.hallway[i]), float(w.along_m[i])) == w.block[i]
    again = make_windows(m, f, 30, seed=2)
    assert np.array_equal(w.rssi_dbm, again.rssi_dbm, equal_nan=True)
    assert not np.array_equal(w.xy, make_windows(m, f, 30, seed=3).xy)


def test_default_map_every_walkway_sees_three_access_points():
    from hallnav.sim.wifi import field_for_map
    from hallnav.sim.world import World
    from tests.conftest import DEFAULT_MAP

    m = load_map(DEFAULT_MAP)
    f = field_for_map(m)
    rng = np.random.default_rng(0)
    pts = np.concatenate([walk(m, rng, np.arange(0.0, 20.0, 1.0))[0] for _ in range(100)])
    mean = f.mean_dbm(pts)
    assert (np.sum(mean > -90.0, axis=1) >= 3).mean() > 0.95
    # The buildings shadow: from ap-sw (inside the south-west block), the walkway two blocks north
    # lies behind three walls, the walkway just south of it behind one.
    world = World.from_map(m, 0)
    assert world.is_walkable((9.0, 28.0)) and world.is_walkable((9.0, -1.0))
    ap_sw = f.ap_ids.index("ap-sw")
    north, south = f.wall_loss_db(np.array([[9.0, 28.0], [9.0, -1.0]]))[:, ap_sw]
    assert north > south + 12.0
    assert f.walls.crossings(f.ap_xy[ap_sw], np.array([[9.0, 28.0], [9.0, -1.0]]))[0].tolist() == [3, 1]


def test_dataset_command_writes_windows(tmp_path):
    import yaml

    path = tmp_path / "small.yaml"
    path.write_text(yaml.safe_dump(SMALL))
    out = tmp_path / "wifi"
    assert main(["dataset", "wifi", "--map", str(path), "--n", "40", "--seed", "1", "--out", str(out)]) == 0
    w = read_windows(out)
    assert len(w) == 40 and w.ap_ids == ["a", "b"] and w.manifest["period_s"] == 2.0
    assert w.manifest["map_hash"] == parse_map(SMALL).hash
    assert main(["dataset", "wifi", "--map", str(path), "--n", "4", "--out", str(out)]) == 1  # exists
    assert main(["dataset", "wifi", "--map", str(path), "--n", "5", "--out", str(out), "--overwrite",
                 "--preset", "paper", "--motion", "stop"]) == 0
    w = read_windows(out)
    assert w.rssi_dbm.shape == (5, 2, 256) and w.manifest["motion"] == "stop"
    assert not list(tmp_path.glob("*.partial"))

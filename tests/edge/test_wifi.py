"""The robot's WiFi source (hallnav/edge/wifi.py): `iw` output parsed from recorded fixtures, never an exception."""

from __future__ import annotations

import os
import stat
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from hallnav.edge.wifi import (
    RssiWindows,
    WifiConfig,
    WifiDataError,
    WifiSource,
    parse_iw_scan,
    read_windows,
    run_command,
    write_windows,
)

DATA = Path(__file__).parent / "data"


def fixture(name: str) -> str:
    return (DATA / f"iw_{name}.txt").read_text()


def test_a_full_scan_with_hidden_networks_and_nested_elements():
    parsed = parse_iw_scan(fixture("scan_campus"))
    by = {b.bssid: b for b in parsed.bss}
    assert len(parsed.bss) == 7
    first = by["aa:bb:cc:00:00:01"]
    assert (first.ssid, first.signal_dbm, first.freq_mhz, first.last_seen_ms, first.associated) == \
        ("campus", -48.0, 2412.0, 24, True)
    assert by["aa:bb:cc:00:00:03"].freq_mhz == 5180.0 and by["aa:bb:cc:00:00:03"].signal_dbm == -81.0
    assert by["11:22:33:44:55:66"].ssid == "" and by["11:22:33:44:55:77"].ssid == ""  # hidden: zeros, empty
    assert by["de:ad:be:ef:00:01"].signal_dbm is None  # no signal line: kept, but counted
    assert parsed.skipped == 1 and "no signal" in parsed.problems[0]
    cafe = by["aa:bb:cc:00:00:04"]  # upper-case address, escaped UTF-8, a nested "SSID List" entry ignored
    assert cafe.ssid == "café guest" and cafe.signal_dbm == -59.0


def test_spaces_instead_of_tabs_and_a_bad_signal_line():
    parsed = parse_iw_scan(fixture("scan_odd_spacing"))
    assert [(b.bssid[-2:], b.signal_dbm) for b in parsed.bss] == [("01", -51.0), ("02", -70.0), ("03", -80.0)]
    assert parsed.bss[0].freq_mhz == 2412.0 and parsed.bss[0].ssid == "campus"
    assert parsed.skipped == 1 and "out of range" in parsed.problems[0]


def test_a_truncated_output_keeps_what_it_has():
    parsed = parse_iw_scan(fixture("scan_truncated"))
    assert [b.signal_dbm for b in parsed.bss] == [-55.0, None]  # "signal: -6" cut off: not -6 dBm
    assert parsed.skipped == 1


@pytest.mark.parametrize("text", ["", "\n\n", "command failed: Device or resource busy (-16)\n",
                                  "BSS zz:zz\n\tsignal: -40.00 dBm\n", "\tsignal: -40.00 dBm\n",
                                  "BSS aa:bb:cc:dd:ee:ff\n\tsignal: nan dBm\n", "\x00\xff\ufffd" * 50])
def test_garbage_never_raises(text):
    parsed = parse_iw_scan(text)
    assert all(b.signal_dbm is None or -120 <= b.signal_dbm <= 0 for b in parsed.bss)


def config(**kw) -> WifiConfig:
    aps = {"ap1": "aa:bb:cc:00:00:01", "ap2": "AA:BB:CC:00:00:04", "ap3": "ssid:campus", "ap4": "ff:ff:ff:ff:ff:ff"}
    return WifiConfig(access_points=kw.pop("access_points", aps), **kw)


def scripted(*outputs):
    """A runner that answers each call with the next output (an exception instance is raised)."""
    calls = []
    queue = list(outputs)

    def run(args, timeout):
        calls.append((args, timeout))
        out = queue.pop(0) if queue else outputs[-1]
        if isinstance(out, BaseException):
            raise out
        return out

    run.calls = calls  # type: ignore[attr-defined]
    return run


def test_the_source_maps_bssids_and_ssids_to_the_maps_access_points():
    runner = scripted(fixture("scan_campus"), fixture("scan_odd_spacing"))
    src = WifiSource(config(window=3), runner=runner)
    assert src.poll() == {"ap1": -48.0, "ap2": -59.0, "ap3": -48.0, "ap4": None}  # ap3: strongest "campus"
    assert runner.calls[0] == (["iw", "dev", "wlan0", "scan"], 8.0)
    src.poll()
    times, rssi = src.window()
    assert times.shape == (3,) and np.isnan(times[0]) and np.all(np.diff(times[1:]) >= 0)
    assert rssi.shape == (4, 3) and np.isnan(rssi[:, 0]).all()  # padded at the start: only two scans yet
    assert rssi[:3, 1].tolist() == [-48.0, -59.0, -48.0]
    assert rssi[0, 2] == -51.0 and rssi[2, 2] == -51.0  # the second scan (odd spacing): no ...:04 in it
    assert np.isnan(rssi[1, 2]) and np.isnan(rssi[3]).all()
    _, picked = src.window(["ap3", "nowhere"])  # a positioner's order; unknown ids are unseen
    assert picked.shape == (2, 3) and picked[0, 2] == -51.0 and np.isnan(picked[1]).all()
    assert src.counters.scans == 2 and src.counters.skipped == 2 and src.counters.failed == 0


def test_failures_are_counted_never_raised():
    runner = scripted(RuntimeError("iw dev wlan0 scan: exit 240: command failed: Operation not permitted (-1)"),
                      fixture("scan_busy"), subprocess.TimeoutExpired("iw", 8), ValueError("odd"), "",
                      fixture("scan_truncated"))
    src = WifiSource(config(window=4), runner=runner)
    assert [src.poll() for _ in range(5)] == [None] * 5
    assert src.counters.failed == 5 and src.counters.scans == 0 and "no BSS" in src.counters.last_error
    row = src.poll()
    assert row is not None and row["ap1"] == -55.0
    assert src.counters.scans == 1


def test_scan_dump_ignores_stale_entries():
    aps = {"a": "aa:bb:cc:00:00:01", "b": "aa:bb:cc:00:00:02", "c": "aa:bb:cc:00:00:03"}
    runner = scripted(fixture("scan_dump_stale"))
    row = WifiSource(config(access_points=aps, mode="dump", max_age_ms=5000), runner=runner).poll()
    assert row == {"a": -50.0, "b": None, "c": -77.0}
    assert runner.calls[0][0] == ["iw", "dev", "wlan0", "scan", "dump"]
    fresh_scan = WifiSource(config(access_points=aps), runner=scripted(fixture("scan_dump_stale"))).poll()
    assert fresh_scan == {"a": -50.0, "b": -60.0, "c": -77.0}  # a triggered scan's entries are all new


def fake_iw(tmp_path: Path, body: str) -> str:
    path = tmp_path / "iw"
    path.write_text("#!/bin/sh\n" + body + "\n")
    path.chmod(path.stat().st_mode | stat.S_IXUSR)
    return str(path)


def test_the_real_subprocess_path(tmp_path):
    iw = fake_iw(tmp_path, f'[ "$1 $2 $3 $4" = "dev wlan1 scan dump" ] || exit 3; cat {DATA / "iw_scan_campus.txt"}')
    src = WifiSource(config(interface="wlan1", mode="dump", iw=iw, max_age_ms=60000))
    assert src.poll() == {"ap1": -48.0, "ap2": -59.0, "ap3": -48.0, "ap4": None}
    slow = fake_iw(tmp_path, "sleep 5")
    t0 = time.monotonic()
    with pytest.raises(RuntimeError, match="no answer in 0.3 s"):
        run_command([slow], 0.3)
    assert time.monotonic() - t0 < 3.0
    with pytest.raises(RuntimeError, match="exit 240: command failed: Operation not permitted"):
        run_command([fake_iw(tmp_path, "echo 'command failed: Operation not permitted (-1)' >&2; exit 240")], 2.0)
    with pytest.raises(RuntimeError, match="install the 'iw' package"):
        run_command([str(tmp_path / "missing-iw")], 2.0)
    src = WifiSource(config(iw=str(tmp_path / "missing-iw")))
    assert src.poll() is None and src.counters.failed == 1


def test_the_thread_scans_at_its_period():
    src = WifiSource(config(period_s=0.05, window=4), runner=scripted(fixture("scan_campus")))
    with src:
        deadline = time.monotonic() + 5.0
        while src.counters.scans < 3 and time.monotonic() < deadline:
            time.sleep(0.02)
    assert src.counters.scans >= 3
    n = src.counters.scans
    time.sleep(0.15)
    assert src.counters.scans == n  # stopped


@pytest.mark.parametrize("kw, match", [
    ({"access_points": {}}, "access_points"),
    ({"access_points": {"a": "aa:bb:cc"}}, r"access_points\.a: expected a BSSID"),
    ({"access_points": {"a": "ssid:"}}, r"access_points\.a"),
    ({"interface": "wlan0; rm -rf /"}, "interface"),
    ({"mode": "active"}, "mode"),
    ({"period_s": 0}, "period_s"),
    ({"window": 0}, "window"),
])
def test_bad_config_is_one_line_naming_the_key(kw, match):
    with pytest.raises(ValueError, match=match):
        config(**kw)


def test_config_from_yaml_mapping():
    cfg = WifiConfig.from_dict({"interface": "wlp2s0", "access_points": {"ap-sw": "aa:bb:cc:00:00:01"},
                                "mode": "dump"})
    assert cfg.command() == ["iw", "dev", "wlp2s0", "scan", "dump"] and cfg.ap_ids == ["ap-sw"]
    with pytest.raises(ValueError, match="unknown key 'rate'"):
        WifiConfig.from_dict({"access_points": {"a": "aa:bb:cc:00:00:01"}, "rate": 2})


def windows(n=5, a=3, w=8) -> RssiWindows:
    rng = np.random.default_rng(0)
    rssi = rng.integers(-95, -40, (n, a, w)).astype(np.float32)
    rssi[0, 0, :2] = np.nan
    manifest = {"access_points": [{"id": f"ap{i}", "xy": [i, 0.0], "tx_power_dbm": 20.0} for i in range(a)],
                "window": w, "map": "m", "map_hash": "00000000"}
    return RssiWindows(rssi, np.tile(np.arange(-w + 1, 1, dtype=np.float32) * 2, (n, 1)),
                       rng.uniform(0, 10, (n, 2)).astype(np.float32), np.ones(n, np.int16),
                       np.zeros(n, np.float32), np.zeros(n, np.int32), manifest)


def test_window_files_round_trip_and_bad_ones_are_named(tmp_path):
    w = windows()
    write_windows(tmp_path / "d", w)
    back = read_windows(tmp_path / "d")
    assert np.array_equal(back.rssi_dbm, w.rssi_dbm, equal_nan=True) and back.ap_ids == ["ap0", "ap1", "ap2"]
    assert back.manifest["n"] == 5 and not [p for p in os.listdir(tmp_path / "d") if "partial" in p]
    with pytest.raises(WifiDataError, match="no manifest.json"):
        read_windows(tmp_path / "nothing")
    (tmp_path / "d" / "windows.npz").write_bytes(b"PK\x03\x04 not a zip")
    with pytest.raises(WifiDataError, match="windows.npz: unreadable"):
        read_windows(tmp_path / "d")
    bad = windows()
    bad.manifest["window"] = 9
    with pytest.raises(WifiDataError, match="manifest window 9"):
        write_windows(tmp_path / "e", bad)

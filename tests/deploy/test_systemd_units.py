"""The systemd units, as deploy/install.sh installs them, checked by systemd itself."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from deploy_helpers import REPO

INSTALL = REPO / "deploy" / "install.sh"
UNITS = ("hallnav-router.service", "hallnav-edge.service", "hallnav-offboard.service", "hallnav-dashboard.service")
ANALYZE = shutil.which("systemd-analyze")
needs_analyze = pytest.mark.skipif(
    ANALYZE is None, reason="systemd-analyze not installed (Debian: apt-get install -y systemd)")


def hallnav_bin(tmp_path: Path) -> str:
    """The real `hallnav` command; a wrapper around this interpreter if not on PATH."""
    found = shutil.which("hallnav")
    if found:
        return found
    wrapper = tmp_path / "hallnav"
    wrapper.write_text(f"#!/bin/sh\nexec {sys.executable} -m hallnav.cli \"$@\"\n")
    wrapper.chmod(0o755)
    return str(wrapper)


def install(prefix: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["sh", str(INSTALL), "--prefix", str(prefix), *args],
                          capture_output=True, text=True, timeout=60)


@pytest.fixture
def installed(tmp_path):
    """deploy/install.sh run into a temp root, ExecStart pointing at the real hallnav."""
    prefix = tmp_path / "root"
    result = install(prefix, "--bin", hallnav_bin(tmp_path))
    assert result.returncode == 0, result.stderr
    return prefix


def unit_settings(path: Path) -> dict[str, list[str]]:
    """Key -> values of a unit file (keys may repeat, as SystemCallFilter= does)."""
    settings: dict[str, list[str]] = {}
    for line in path.read_text().splitlines():
        if "=" in line and not line.startswith(("#", ";", "[")):
            key, value = line.split("=", 1)
            settings.setdefault(key.strip(), []).append(value.strip())
    return settings


@needs_analyze
def test_systemd_analyze_verify_passes_cleanly(installed):
    units = [str(installed / "etc/systemd/system" / name) for name in UNITS]
    result = subprocess.run([ANALYZE, "verify", "--man=no", *units], capture_output=True, text=True, timeout=60)
    # verify exits 0 even for unknown keys or unparsable values: it only warns.
    assert result.returncode == 0 and result.stdout == "" and result.stderr == "", result.stderr


@needs_analyze
def test_verify_would_catch_a_broken_unit(installed, tmp_path):
    # The check above is meaningful: a missing binary or a typo fails it.
    source = (installed / "etc/systemd/system/hallnav-router.service").read_text()
    broken = tmp_path / "hallnav-router.service"
    broken.write_text(re.sub(r"^ExecStart=\S+", "ExecStart=/nonexistent/hallnav", source, flags=re.M))
    result = subprocess.run([ANALYZE, "verify", "--man=no", str(broken)], capture_output=True, text=True)
    assert result.returncode != 0 and "not executable" in result.stderr
    broken.write_text(source.replace("ProtectSystem=", "ProtectSytem="))
    result = subprocess.run([ANALYZE, "verify", "--man=no", str(broken)], capture_output=True, text=True)
    assert "Unknown key 'ProtectSytem'" in result.stderr


@needs_analyze
@pytest.mark.parametrize("name", UNITS)
def test_security_exposure_is_low(installed, name):
    result = subprocess.run([ANALYZE, "security", "--offline=yes", "--no-pager",
                             str(installed / "etc/systemd/system" / name)],
                            capture_output=True, text=True, timeout=60)
    match = re.search(r"Overall exposure level for \S+: (\d+\.\d+)", result.stdout + result.stderr)
    assert match, result.stdout + result.stderr
    assert float(match.group(1)) <= 2.5, result.stdout


@pytest.mark.parametrize("name, watchdog, command", [
    ("hallnav-router.service", "10s", "router --config /etc/hallnav/zenoh/router.json5"),
    ("hallnav-edge.service", "5s", "edge --config /etc/hallnav/edge.yaml"),
    ("hallnav-offboard.service", "10s", "offboard --config /etc/hallnav/offboard.yaml"),
    ("hallnav-dashboard.service", "10s",
     "dashboard --zenoh-config /etc/hallnav/zenoh/dashboard.json5 --host 0.0.0.0 --port 8080"),
])
def test_units_are_supervised_services(installed, tmp_path, name, watchdog, command):
    s = unit_settings(installed / "etc/systemd/system" / name)
    assert s["Type"] == ["notify"] and s["NotifyAccess"] == ["main"]
    assert s["WatchdogSec"] == [watchdog]
    assert s["Restart"] == ["on-failure"]
    assert s["KillSignal"] == ["SIGTERM"] and "TimeoutStopSec" in s
    assert s["User"] == ["hallnav"] and s["StateDirectory"] == ["hallnav"]
    assert s["ExecStart"] == [f"{hallnav_bin(tmp_path)} {command}"]
    for hardening in ("NoNewPrivileges", "ProtectHome", "PrivateTmp", "ProtectKernelTunables"):
        assert s[hardening] == ["yes"], hardening
    assert s["ProtectSystem"] == ["strict"]
    assert s["CapabilityBoundingSet"] == [""]
    assert set(s["RestrictAddressFamilies"][0].split()) == {"AF_UNIX", "AF_INET", "AF_INET6", "AF_NETLINK"}


def test_edge_may_open_cameras_and_nothing_else():
    s = unit_settings(REPO / "deploy/systemd/hallnav-edge.service")
    assert s["SupplementaryGroups"] == ["video"]
    assert s["DevicePolicy"] == ["closed"]
    assert s["DeviceAllow"] == ["char-video4linux rw"]
    for name in ("hallnav-router.service", "hallnav-offboard.service", "hallnav-dashboard.service"):
        assert unit_settings(REPO / "deploy/systemd" / name)["PrivateDevices"] == ["yes"]


def test_install_is_idempotent_and_keeps_local_edits(installed, tmp_path):
    zenoh_dir = installed / "etc/hallnav/zenoh"
    router_json5 = (zenoh_dir / "router.json5").read_text()
    assert 'dictionary_file: "/etc/hallnav/zenoh/credentials.txt"' in router_json5
    assert 'root_ca_certificate: "/etc/hallnav/zenoh/tls/ca.pem"' in router_json5
    assert oct((zenoh_dir / "credentials.txt").stat().st_mode & 0o777) == "0o640"
    (zenoh_dir / "credentials.txt").write_text("edge:a-real-password\n")
    unit = installed / "etc/systemd/system/hallnav-edge.service"
    unit.write_text("stale\n")

    again = install(installed, "--bin", hallnav_bin(tmp_path))
    assert again.returncode == 0, again.stderr
    assert f"kept existing {zenoh_dir / 'credentials.txt'}" in again.stdout
    assert (zenoh_dir / "credentials.txt").read_text() == "edge:a-real-password\n"
    assert (zenoh_dir / "router.json5").read_text() == router_json5
    assert unit.read_text() == (REPO / "deploy/systemd/hallnav-edge.service").read_text().replace(
        "/usr/local/bin/hallnav", hallnav_bin(tmp_path))


def test_dry_run_writes_nothing(tmp_path):
    prefix = tmp_path / "root"
    result = install(prefix, "--dry-run")
    assert result.returncode == 0, result.stderr
    assert "+ install -d -m 0750" in result.stdout
    assert not prefix.exists()


def test_install_refuses_bad_options(tmp_path):
    assert install(tmp_path, "--bin", "relative/hallnav").returncode == 2
    result = subprocess.run(["sh", str(INSTALL), "--frobnicate"], capture_output=True, text=True)
    assert result.returncode == 2 and "unknown option '--frobnicate'" in result.stderr

"""hallnav installed from its wheel, away from the source tree, finds its shipped files.

The wheel is built from this checkout and installed into a fresh environment
whose only other packages are this venv's dependencies; every command then
runs from an empty working directory. Configs name files relative to
themselves, so the installed deploy/config/edge.yaml must find the installed
map and model under <prefix>/share/hallnav.
"""

from __future__ import annotations

import json
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

PROBE = """
import json, sys
from hallnav.edge.config import load_edge_config
from hallnav.offboard.config import load
from hallnav.shared import paths
import hallnav
cfg = load_edge_config(str(paths.shipped("deploy/config/edge.yaml")))
off = load(str(paths.shipped("deploy/config/offboard.yaml")))
print(json.dumps({"package": hallnav.__file__, "root": str(paths.data_root()), "map": cfg.map,
                  "model": cfg.perception.model, "zenoh": cfg.zenoh.config_file, "offboard_map": off.map}))
"""


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    work = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                    "-w", str(work / "dist"), str(REPO)], check=True, capture_output=True, timeout=300)
    env_dir = work / "env"
    subprocess.run([sys.executable, "-m", "venv", str(env_dir)], check=True, timeout=300)
    python = env_dir / "bin" / "python"
    wheel = next((work / "dist").glob("hallnav-*.whl"))
    # The new environment's own pip, before it can see this venv: another pip would uninstall
    # this venv's editable hallnav to put the wheel elsewhere.
    subprocess.run([str(python), "-m", "pip", "install", "--no-deps", "--no-index", "-q", str(wheel)],
                   check=True, capture_output=True, timeout=300)
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    # This venv's dependencies, but not its editable hallnav (its .pth files are not read from here).
    (site / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    empty = work / "cwd"
    empty.mkdir()
    return env_dir, python, empty


def test_the_installed_configs_find_the_installed_map_model_and_logins(installed):
    env_dir, python, cwd = installed
    out = subprocess.run([str(python), "-c", PROBE], cwd=cwd, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    found = json.loads(out.stdout)
    share = env_dir / "share" / "hallnav"
    assert not found["package"].startswith(str(REPO)), found     # the wheel's copy, not the checkout
    assert found["root"] == str(share)
    assert found["map"] == str(share / "deploy" / "maps" / "default.yaml") == found["offboard_map"]
    assert found["model"] == str(share / "models" / "default.onnx")
    assert found["zenoh"] == str(share / "deploy" / "zenoh" / "edge.json5")
    for key in ("map", "zenoh"):
        assert Path(found[key]).is_file()


def test_the_installed_command_plans_on_the_shipped_map_from_anywhere(installed):
    env_dir, python, cwd = installed
    map_ = env_dir / "share" / "hallnav" / "deploy" / "maps" / "default.yaml"
    route = subprocess.run([str(python), "-m", "hallnav.cli", "route", str(map_), "1", "library"], cwd=cwd,
                           capture_output=True, text=True, timeout=120)
    assert route.returncode == 0 and "to hallway 3 at 0.60" in route.stdout, route.stderr   # the library
    check = subprocess.run([str(python), "-m", "hallnav.cli", "router", "--check"], cwd=cwd,
                           capture_output=True, text=True, timeout=120)
    assert check.returncode == 0 and str(env_dir / "share") in check.stdout, check.stderr

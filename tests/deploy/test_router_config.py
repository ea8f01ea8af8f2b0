"""Loading the router config: paths, credentials checks, `hallnav router --check`."""

from __future__ import annotations

import json
import shutil

import pytest

from hallnav.cli import main
from hallnav.deploy import router
from hallnav.shared.errors import CommandError

from deploy_helpers import ROLES, ZENOH_DIR


@pytest.fixture
def config_copy(tmp_path):
    """deploy/zenoh/ copied to a temp folder, so a test can spoil it."""
    folder = tmp_path / "zenoh"
    shutil.copytree(ZENOH_DIR, folder)
    return folder


def test_shipped_credentials_match_every_role_config():
    import zenoh

    users = router.read_credentials(ZENOH_DIR / "credentials.txt")
    assert sorted(users) == sorted(ROLES)
    for role in ROLES:
        config = zenoh.Config.from_file(str(ZENOH_DIR / f"{role}.json5"))
        assert json.loads(config.get_json("transport/auth/usrpwd/user")) == role
        assert json.loads(config.get_json("transport/auth/usrpwd/password")) == users[role]
        assert json.loads(config.get_json("scouting/multicast/enabled")) is False
        assert json.loads(config.get_json("mode")) == "client"


def test_relative_credentials_path_is_resolved_against_the_config(config_copy, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)  # not the config's folder
    config, plan = router.load_router_config(config_copy / "router.json5", ["tcp/127.0.0.1:1"])
    assert json.loads(config.get_json("transport/auth/usrpwd/dictionary_file")) == str(config_copy / "credentials.txt")
    assert plan.listen == ("tcp/127.0.0.1:1",)
    assert plan.users == tuple(sorted(ROLES))
    assert plan.demo_users == plan.users
    assert plan.acl_default == "deny" and plan.acl_rules > 10


def test_comment_line_in_credentials_is_refused(config_copy):
    # zenoh itself would accept this line as user "# demo" with password " change me".
    path = config_copy / "credentials.txt"
    path.write_text("# demo: change me\n" + path.read_text())
    with pytest.raises(CommandError, match=r"credentials.txt:1: comment lines are not allowed"):
        router.load_router_config(config_copy / "router.json5")


@pytest.mark.parametrize("lines, message", [
    ("edge", ":3: expected 'user:password'"),
    ("edge:", ":3: expected 'user:password'"),
    ("edge:a\nedge:b", ":4: user 'edge' is listed twice"),
])
def test_bad_credentials_lines_name_the_line(tmp_path, lines, message):
    path = tmp_path / "credentials.txt"
    path.write_text("operator:x\n\n" + lines + "\n")
    with pytest.raises(CommandError) as info:
        router.read_credentials(path)
    assert str(info.value).startswith(f"{path}{message}")


def test_missing_credentials_file_is_one_clear_error(config_copy):
    (config_copy / "credentials.txt").unlink()
    with pytest.raises(CommandError, match="cannot read credentials file .*credentials.txt"):
        router.load_router_config(config_copy / "router.json5")


def test_a_client_config_is_not_a_router_config():
    with pytest.raises(CommandError, match=r"mode is 'client', expected \"router\""):
        router.load_router_config(ZENOH_DIR / "edge.json5")


def test_unknown_config_key_is_reported_without_rust_paths(tmp_path):
    path = tmp_path / "router.json5"
    path.write_text('{ mode: "router", listen: { endpoints: ["tcp/127.0.0.1:0"] }, colour: "blue" }')
    with pytest.raises(CommandError) as info:
        router.load_router_config(path)
    assert "unknown field `colour`" in str(info.value)
    assert ".rs:" not in str(info.value)


def test_check_command(capsys, config_copy):
    assert main(["router", "--config", str(config_copy / "router.json5"), "--check"]) == 0
    out, err = capsys.readouterr()
    assert "ok; listening on tcp/0.0.0.0:7447; 4 logins; access control deny-by-default" in out
    assert "demo passwords in use" in err

    (config_copy / "credentials.txt").write_text("edge\n")
    assert main(["router", "--config", str(config_copy / "router.json5"), "--check"]) == 1
    _out, err = capsys.readouterr()
    assert err.startswith("hallnav router: ") and "credentials.txt:1: expected 'user:password'" in err

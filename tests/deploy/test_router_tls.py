"""TLS with client certificates (mTLS) plus logins, using deploy/zenoh/make-certs.sh."""

from __future__ import annotations

import json
import shutil
import subprocess

import pytest

from hallnav.deploy import router
from hallnav.shared.session import open_session

from deploy_helpers import REPO, free_port, role_config

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl not installed")


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tls")
    subprocess.run(["sh", str(REPO / "deploy/zenoh/make-certs.sh"), str(folder), "127.0.0.1", "edge"],
                   check=True, capture_output=True, timeout=60)
    return folder


def _tls_client(role, endpoint, tls):
    import zenoh

    config = role_config(role, endpoint).to_zenoh()
    config.insert_json5("transport/link/tls", json.dumps(tls))
    return zenoh.open(config)


def test_mtls_router_admits_only_certified_logged_in_clients(certs):
    import zenoh

    endpoint = f"tls/127.0.0.1:{free_port()}"
    config, _plan = router.load_router_config(REPO / "deploy/zenoh/router.json5", [endpoint])
    config.insert_json5("transport/link/tls", json.dumps({
        "root_ca_certificate": str(certs / "ca.pem"),
        "listen_private_key": str(certs / "router-key.pem"),
        "listen_certificate": str(certs / "router-cert.pem"),
        "enable_mtls": True,
    }))
    session = zenoh.open(config)
    try:
        mtls = {"root_ca_certificate": str(certs / "ca.pem"), "enable_mtls": True,
                "connect_private_key": str(certs / "edge-key.pem"),
                "connect_certificate": str(certs / "edge-cert.pem")}
        edge = _tls_client("edge", endpoint, mtls)
        try:
            assert edge.info.routers_zid() == [session.zid()]
        finally:
            edge.close()
        # The CA alone is not enough: no client certificate, no session...
        with pytest.raises(zenoh.ZError):
            _tls_client("edge", endpoint, {"root_ca_certificate": str(certs / "ca.pem")})
        # ...and a certificate does not replace the login.
        with pytest.raises(zenoh.ZError):
            config = role_config("edge", endpoint, user="edge", password="wrong").to_zenoh()
            config.insert_json5("transport/link/tls", json.dumps(mtls))
            zenoh.open(config)
        # Plain TCP clients cannot talk to a TLS listener at all.
        with pytest.raises(RuntimeError):
            open_session(role_config("edge", endpoint.replace("tls/", "tcp/")))
    finally:
        session.close()

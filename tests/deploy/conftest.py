"""Fixtures for tests/deploy: one real `hallnav router` process, a login per role."""

from __future__ import annotations

import pytest

from deploy_helpers import ROLES, role_config


@pytest.fixture(scope="module")
def sessions(router):
    """A logged-in session per role, each from its shipped config file."""
    from hallnav.shared.session import open_session

    opened = {}
    try:
        for role in ROLES:
            opened[role] = open_session(role_config(role, router.endpoint))
        yield opened
    finally:
        for session in opened.values():
            session.close()

"""Lint and type checks as part of the test command, configured in pyproject.toml.

``ruff check hallnav tests`` and ``mypy`` (hallnav/shared, edge and offboard) run as
they would by hand from the repository root, with the tools of this interpreter's
environment (the ``dev`` extra). A failure shows the tool's own report.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _check(*args: str) -> None:
    done = subprocess.run([sys.executable, "-m", *args], cwd=REPO, capture_output=True, text=True, timeout=180)
    if done.returncode != 0:
        pytest.fail(f"{' '.join(args)} (exit {done.returncode}):\n{done.stdout}{done.stderr}", pytrace=False)


def test_ruff_finds_nothing():
    _check("ruff", "check", "--output-format", "concise", "hallnav", "tests")


def test_mypy_finds_nothing():
    _check("mypy")  # the files and options are [tool.mypy]'s

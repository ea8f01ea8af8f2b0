"""Where files named in configs, and the files hallnav ships, are found.

One rule for every config: a relative path in a config file is taken from
the folder of that config file (``~`` is expanded; absolute paths stay). A
path typed on the command line is taken from the working directory, as a
shell user expects. The shipped files (``deploy/`` and ``models/``) are found
in the source tree when hallnav runs from a checkout, else in
``<prefix>/share/hallnav`` where the wheel installs them.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

_SOURCE_ROOT = Path(__file__).resolve().parents[2]


def resolve(value: str | Path, base: str | Path | None) -> Path:
    """``value`` from a config file in folder ``base`` (None: the working directory)."""
    path = Path(value).expanduser()
    if not path.is_absolute():
        path = (Path(base) if base is not None else Path.cwd()) / path
    return Path(os.path.normpath(path.absolute()))


def data_root() -> Path:
    """The folder holding ``deploy/`` and ``models/``: the source checkout, else the installed data."""
    if (_SOURCE_ROOT / "deploy" / "maps").is_dir():
        return _SOURCE_ROOT
    return Path(sys.prefix) / "share" / "hallnav"


def shipped(relative: str) -> Path:
    """A shipped file, e.g. ``shipped("deploy/config/edge.yaml")``."""
    return data_root() / relative

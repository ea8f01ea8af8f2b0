"""``python -m hallnav.dashboard ARGS``: the dashboard server, exactly as ``hallnav dashboard ARGS``."""

from __future__ import annotations

import argparse
import sys

from hallnav.dashboard import server
from hallnav.shared.errors import CommandError


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="hallnav dashboard", description=server.__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    server.add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return server.run(args)
    except CommandError as exc:
        print(f"hallnav dashboard: {exc}", file=sys.stderr)
        return exc.code


if __name__ == "__main__":
    sys.exit(main())

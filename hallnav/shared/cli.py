"""`hallnav map check` and `hallnav map render`: validate and draw map files.

Usage:
    hallnav map check deploy/maps/default.yaml
    hallnav map render deploy/maps/default.yaml -o map.png
"""

from __future__ import annotations

import argparse

from hallnav.shared.errors import CommandError


def _check(args: argparse.Namespace) -> int:
    from hallnav.shared.mapfile import MapError, load_map

    try:
        m = load_map(args.file)
    except MapError as exc:
        raise CommandError(str(exc), 1) from None
    total = sum(m.directed[h.ids[0]].length for h in m.hallways)
    loops = len(m.hallways) - len(m.intersections) + 1
    curved = sum(1 for h in m.hallways if h.via)
    print(f"{args.file}: ok: map {m.name!r}, hash {m.hash}")
    print(f"  {len(m.intersections)} intersections, {len(m.hallways)} hallways ({len(m.directed)} directed IDs), "
          f"{total:.1f} m of hallway, {loops} independent loop(s), {curved} curved")
    places = ", ".join(f"{p.name} (hallway {p.hallway} at {p.at:.2f})" for p in m.places.values())
    print(f"  places: {places or 'none'}")
    return 0


def _render(args: argparse.Namespace) -> int:
    from hallnav.shared.atomic import write_image
    from hallnav.shared.mapdraw import render_map
    from hallnav.shared.mapfile import MapError, load_map

    try:
        m = load_map(args.file)
    except MapError as exc:
        raise CommandError(str(exc), 1) from None
    if args.scale <= 0:
        raise CommandError(f"--scale must be > 0 pixels per metre, got {args.scale}", 2)
    try:
        write_image(args.output, render_map(m, px_per_m=args.scale))
    except (ValueError, OSError) as exc:
        raise CommandError(str(exc), 1) from None
    print(f"wrote {args.output}")
    return 0


def register(groups: dict) -> None:
    check = groups["map"].add_parser(
        "check", help="validate a map file",
        description="Validate a map file: unknown intersections, duplicate or out-of-range IDs, "
                    "bad widths, unreachable hallways. Prints a summary; exit 1 with the line at fault.")
    check.add_argument("file", help="map YAML file, e.g. deploy/maps/default.yaml")
    check.set_defaults(func=_check)
    render = groups["map"].add_parser(
        "render", help="draw a map as a topological map figure",
        description="Draw a map like paper A's Figure 2: intersections as numbered vertices, each "
                    "directed hallway ID beside its edge on the side of travel, places marked.")
    render.add_argument("file", help="map YAML file")
    render.add_argument("-o", "--output", required=True, help="output image to write (.png or .jpg)")
    render.add_argument("--scale", type=float, default=14.0, help="pixels per metre (default 14)")
    render.set_defaults(func=_render)

"""`hallnav map check`, `render` and `generate`: validate, draw and make map files.

Usage:
    hallnav map check deploy/maps/default.yaml
    hallnav map render deploy/maps/default.yaml -o map.png
    hallnav map render deploy/maps/plaza.yaml -o path.png --path 0,10 26,10
    hallnav map generate --seed 7 -o campus7.yaml
"""

from __future__ import annotations

import argparse

from hallnav.shared.errors import CommandError


def _check(args: argparse.Namespace) -> int:
    from hallnav.shared.mapfile import MapError, load_map, turn_collisions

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
    for warning in turn_collisions(m):
        print(f"  warning: {warning}")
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
    if args.path is not None:
        return _render_path(m, args)
    try:
        write_image(args.output, render_map(m, px_per_m=args.scale))
    except (MapError, ValueError, OSError) as exc:
        raise CommandError(str(exc), 1) from None
    print(f"wrote {args.output}")
    return 0


def _point(text: str) -> tuple[float, float]:
    import math

    parts = text.split(",")
    try:
        x, y = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a point x,y in metres, got {text!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise argparse.ArgumentTypeError(f"expected a point x,y in metres, got {text!r}")
    return x, y


def _render_path(m, args: argparse.Namespace) -> int:
    """``--path START GOAL``: the A* path across the map's occupancy grid, paper B's Fig. 8 style."""
    from hallnav.shared.atomic import write_image
    from hallnav.shared.mapdraw import render_path
    from hallnav.shared.mapfile import MapError
    from hallnav.shared.occupancy import plan_path

    if m.occupancy_path is None:
        raise CommandError(f"--path: map {args.file} has no occupancy grid (no 'occupancy' key)", 2)
    if not args.robot_radius >= 0.0:
        raise CommandError(f"--robot-radius must be >= 0 m, got {args.robot_radius}", 2)
    start, goal = args.path
    try:
        grid = m.occupancy
        cost = grid.inflate(args.robot_radius)
        path = plan_path(grid, start, goal, args.robot_radius, cost=cost)
    except (MapError, ValueError) as exc:
        raise CommandError(f"--path: {exc}", 2) from None
    title = (f"map {m.name}: ({start[0]:g}, {start[1]:g}) -> ({goal[0]:g}, {goal[1]:g}) m, "
             f"robot radius {args.robot_radius:g} m")
    try:
        write_image(args.output, render_path(grid, cost, start, goal, path, px_per_m=args.scale, title=title))
    except (ValueError, OSError) as exc:
        raise CommandError(str(exc), 1) from None
    print(f"wrote {args.output}")
    if path is None:
        raise CommandError(f"no path from {start} to {goal}: the goal is unreachable or inside the inflated area", 5)
    return 0


def _generate(args: argparse.Namespace) -> int:
    import sys

    from hallnav.shared.atomic import write_text
    from hallnav.shared.mapgen import MapGenError, generate_map, map_yaml

    try:
        data = generate_map(args.seed, args.hallways)
    except MapGenError as exc:
        raise CommandError(str(exc), 2) from None
    option = f" --hallways {args.hallways}" if args.hallways is not None else ""
    text = map_yaml(data, f"A random campus: hallnav map generate --seed {args.seed}{option}")
    if args.output in (None, "-"):
        sys.stdout.write(text)
        return 0
    try:
        write_text(args.output, text)
    except OSError as exc:
        raise CommandError(f"{args.output}: cannot write ({exc.strerror})", 1) from None
    print(f"wrote {args.output}: map {data['map']!r}, {len(data['intersections'])} intersections, "
          f"{len(data['hallways'])} hallways")
    return 0


def register(groups: dict) -> None:
    from hallnav.shared import mapgen  # light: the standard library only

    check = groups["map"].add_parser(
        "check", help="validate a map file",
        description="Validate a map file: unknown intersections, duplicate or out-of-range IDs, "
                    "bad widths, unreachable hallways. Prints a summary; exit 1 with the line at fault. "
                    "Warns (exit still 0) where two exits from one incoming hallway get the same turn "
                    "class (two 'straight', two 'left', ...): routes still drive, as the edge steers by "
                    "the exit's heading, but the turn name alone does not tell those exits apart.")
    check.add_argument("file", help="map YAML file, e.g. deploy/maps/default.yaml")
    check.set_defaults(func=_check)
    render = groups["map"].add_parser(
        "render", help="draw a map as a topological map figure",
        description="Draw a map like paper A's Figure 2: intersections as numbered vertices, each "
                    "directed hallway ID beside its edge on the side of travel, places marked. A map "
                    "with an occupancy grid (its 'occupancy' key) has it as the background: obstacles "
                    "dark, unknown grey, free white.\n\n"
                    "With --path START GOAL (points x,y in metres) it draws instead the A* path across "
                    "the occupancy grid in the style of paper B's Fig. 8: obstacles, the inflated area "
                    "the robot's radius keeps it out of, the path, start and goal, with a legend; exit "
                    "5 (the figure still written) where there is no path.\n\n"
                    "examples:\n"
                    "  hallnav map render deploy/maps/default.yaml -o map.png\n"
                    "  hallnav map render deploy/maps/plaza.yaml -o path.png --path 0,10 26,10",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    render.add_argument("file", help="map YAML file")
    render.add_argument("-o", "--output", required=True, help="output image to write (.png or .jpg)")
    render.add_argument("--scale", type=float, default=14.0, help="pixels per metre (default 14)")
    render.add_argument("--path", nargs=2, type=_point, metavar=("START", "GOAL"), default=None,
                        help="draw the A* path between two points x,y (metres) on the map's occupancy grid")
    render.add_argument("--robot-radius", type=float, metavar="M", default=0.45,
                        help="with --path: metres kept clear of obstacles (default 0.45)")
    render.set_defaults(func=_render)
    gen = groups["map"].add_parser(
        "generate", help="write a random campus map (for the simulator)",
        description=mapgen.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    gen.add_argument("--seed", type=int, required=True, help="random seed (>= 0); the same seed gives the same file")
    gen.add_argument("-o", "--output", metavar="FILE", help="map file to write (default: standard output)")
    gen.add_argument("--hallways", type=int, metavar="N",
                     help=f"physical hallways, {mapgen.MIN_HALLWAYS}..{mapgen.MAX_HALLWAYS} "
                          "(default: 10..20, drawn from the seed)")
    gen.set_defaults(func=_generate)

"""The topological map: hallways (directed edges) and intersections (vertices).

A map file is YAML (see README, "Map format")::

    map: cs-building
    intersections:
      - {id: 1, xy: [0.0, 0.0]}
    hallways:
      - {ids: [1, 2], from: 1, to: 2, width: 3.0}
      - {ids: [3, 4], from: 2, to: 3, width: 2.5, via: [[45, 10]]}
    places:
      - {name: library, hallway: 3, at: 0.6}
    occupancy: plaza_occupancy.yaml   # optional: a ROS map_server grid, relative to this file
    blocks:                           # optional: paper B's positioning regions
      length: 1.1                     # every directed hallway cut into blocks of about this length (m)
      cuts: [{hallway: 3, at: [2.0, 4.5]}]   # or explicit boundaries (m from the start) for some
    access_points:                    # optional: WiFi access points for positioning
      - {id: ap1, xy: [10.0, 4.0], tx_power_dbm: 20.0}

``load_map`` validates everything and raises ``MapError`` whose message names
the file and line at fault. The result is pure data plus geometry helpers; the
planner, the simulator, the edge and the renderer all read the same ``Map``.

``occupancy`` names an occupancy grid in ROS ``map_server``'s format (see
``hallnav.shared.occupancy``) for the open areas and floors the hallways
cross: the metric paths there are planned on it. Its YAML is validated at
load; its image is decoded on first use of ``Map.occupancy``. It is not part
of ``Map.hash`` or ``to_dict``: the hash names the topology a model was
trained on, and a map served to a robot carries no file paths.

``blocks`` cut each directed hallway into paper B's positioning regions (by
default equal blocks of about 1.1 m, ``Map.block_bounds``); ``access_points``
are WiFi transmitters. Neither is part of ``Map.hash``; both are in ``to_dict``.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from hallnav.shared import occupancy as occupancy_grid
from hallnav.shared import paths
from hallnav.shared.contract import MAX_HALLWAY_ID

MIN_ID = 1
MAX_ID = MAX_HALLWAY_ID

TURNS = ("straight", "left", "right", "back")


class MapError(ValueError):
    """A map file is invalid; the message is one line naming file, line and fault."""


class _LineLoader(yaml.SafeLoader):
    """SafeLoader that remembers the source line of every mapping."""


class _LineDict(dict):
    line: int = 0
    key_lines: dict[Any, int]


def _construct_mapping(loader: _LineLoader, node: yaml.MappingNode) -> _LineDict:
    mapping = _LineDict(loader.construct_mapping(node, deep=True))
    mapping.line = node.start_mark.line + 1
    mapping.key_lines = {k.value: k.start_mark.line + 1 for k, _ in node.value if isinstance(k, yaml.ScalarNode)}
    return mapping


_LineLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


@dataclass(frozen=True)
class Intersection:
    id: int
    xy: tuple[float, float]


@dataclass(frozen=True)
class Place:
    name: str
    hallway: int  # directed ID
    at: float  # fraction along the directed hallway, 0..1


@dataclass(frozen=True)
class AccessPoint:
    """A WiFi access point at a known point of the map."""

    id: str
    xy: tuple[float, float]
    tx_power_dbm: float  # transmit power, dBm (a typical indoor access point: 15..20)


DEFAULT_BLOCK_M = 1.1  # paper B: blocks 100-120 cm apart
BLOCK_M_RANGE = (0.3, 10.0)


@dataclass(frozen=True)
class Hallway:
    """A physical hallway; ``ids[0]`` runs from→to, ``ids[1]`` to→from."""

    ids: tuple[int, int]
    start: int
    end: int
    width: float
    via: tuple[tuple[float, float], ...] = ()


@dataclass(frozen=True, eq=False)
class DirectedHallway:
    """One direction of travel along a physical hallway."""

    id: int
    reverse_id: int
    start: int  # intersection ID it leaves
    end: int  # intersection ID it reaches
    width: float
    polyline: np.ndarray  # (k, 2) metres, from start to end intersection centre
    hallway_index: int

    @cached_property
    def cumulative(self) -> np.ndarray:
        seg = np.linalg.norm(np.diff(self.polyline, axis=0), axis=1)
        return np.concatenate([[0.0], np.cumsum(seg)])

    @cached_property
    def length(self) -> float:
        return float(self.cumulative[-1])

    def point_at(self, s: float) -> np.ndarray:
        """Point at arclength ``s`` metres from the start (clamped)."""
        cum = self.cumulative
        s = min(max(s, 0.0), cum[-1])
        i = int(np.searchsorted(cum, s, side="right") - 1)
        i = min(i, len(cum) - 2)
        t = (s - cum[i]) / max(cum[i + 1] - cum[i], 1e-12)
        return self.polyline[i] + t * (self.polyline[i + 1] - self.polyline[i])

    def heading_at(self, s: float) -> float:
        """Direction of travel (radians, CCW from +x) at arclength ``s``."""
        cum = self.cumulative
        s = min(max(s, 0.0), cum[-1])
        i = int(np.searchsorted(cum, s, side="right") - 1)
        i = min(max(i, 0), len(cum) - 2)
        d = self.polyline[i + 1] - self.polyline[i]
        return math.atan2(d[1], d[0])

    @cached_property
    def start_heading(self) -> float:
        return self.heading_at(0.0)

    @cached_property
    def end_heading(self) -> float:
        return self.heading_at(self.length)

    def project(self, xy: np.ndarray) -> tuple[float, float]:
        """(arclength, signed lateral offset, + = left) of the closest polyline point."""
        best = (math.inf, 0.0, 0.0)
        cum = self.cumulative
        p = np.asarray(xy, dtype=float)
        for i in range(len(self.polyline) - 1):
            a, b = self.polyline[i], self.polyline[i + 1]
            d = b - a
            seg_len = float(np.hypot(*d))
            t = float(np.clip(np.dot(p - a, d) / max(seg_len**2, 1e-12), 0.0, 1.0))
            q = a + t * d
            dist = float(np.hypot(*(p - q)))
            if dist < best[0]:
                lateral = (d[0] * (p[1] - a[1]) - d[1] * (p[0] - a[0])) / max(seg_len, 1e-12)
                best = (dist, cum[i] + t * seg_len, lateral)
        return best[1], best[2]


def classify_turn(heading_in: float, heading_out: float) -> str:
    """The turn from one heading to another: straight, left, right or back."""
    delta = math.degrees(math.atan2(math.sin(heading_out - heading_in), math.cos(heading_out - heading_in)))
    if abs(delta) < 45.0:
        return "straight"
    if 45.0 <= delta <= 135.0:
        return "left"
    if -135.0 <= delta <= -45.0:
        return "right"
    return "back"


@dataclass(eq=False)
class Map:
    name: str
    intersections: dict[int, Intersection]
    hallways: list[Hallway]
    directed: dict[int, DirectedHallway]
    places: dict[str, Place]
    source: str = ""
    occupancy_path: Path | None = None  # the map_server YAML, resolved against the map file's folder
    block_m: float = DEFAULT_BLOCK_M
    block_cuts: dict[int, tuple[float, ...]] = field(default_factory=dict)  # explicit inner boundaries, metres
    access_points: tuple[AccessPoint, ...] = ()
    blocks_given: bool = False  # the file has a ``blocks`` key (then to_dict carries it)

    @cached_property
    def occupancy(self) -> occupancy_grid.OccupancyGrid | None:
        """The occupancy grid (decoded once, on first use), or None for a map without one."""
        if self.occupancy_path is None:
            return None
        try:
            return occupancy_grid.load_occupancy(self.occupancy_path)
        except occupancy_grid.OccupancyError as exc:
            raise MapError(f"{self.source}: occupancy: {exc}") from None

    @cached_property
    def hash(self) -> str:
        """Short content hash of the topology; predictions and model checkpoints carry it."""
        canon = json.dumps(self._topology(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(canon.encode()).hexdigest()[:8]

    def block_bounds(self, directed_id: int) -> np.ndarray:
        """Block boundaries of a directed hallway, metres from its start: [0, ..., length]."""
        return self._block_bounds[directed_id]

    @cached_property
    def _block_bounds(self) -> dict[int, np.ndarray]:
        out = {}
        for hid, d in self.directed.items():
            if hid in self.block_cuts:
                inner = [c for c in self.block_cuts[hid] if 0.0 < c < d.length]
                out[hid] = np.array([0.0, *inner, d.length])
            else:
                out[hid] = np.linspace(0.0, d.length, max(1, round(d.length / self.block_m)) + 1)
        return out

    @cached_property
    def blocks(self) -> list[tuple[int, int]]:
        """Every block of the map as (directed hallway, index along it); a block's class is its position here."""
        return [(hid, k) for hid in sorted(self.directed) for k in range(len(self.block_bounds(hid)) - 1)]

    @cached_property
    def _block_index(self) -> dict[tuple[int, int], int]:
        return {b: i for i, b in enumerate(self.blocks)}

    def block_at(self, directed_id: int, s: float) -> int:
        """The class (index into ``blocks``) of the block ``s`` metres along a directed hallway (clamped)."""
        bounds = self.block_bounds(directed_id)
        k = int(np.clip(np.searchsorted(bounds, s, side="right") - 1, 0, len(bounds) - 2))
        return self._block_index[(directed_id, k)]

    def block_centre(self, block: int) -> tuple[int, float]:
        """(directed hallway, metres from its start) of a block's centre."""
        hid, k = self.blocks[block]
        bounds = self.block_bounds(hid)
        return hid, float(bounds[k] + bounds[k + 1]) / 2.0

    def successors(self, directed_id: int) -> list[tuple[int, str]]:
        """Directed hallways leaving the end of ``directed_id``, each with its turn."""
        return self._successors[directed_id]

    @cached_property
    def _successors(self) -> dict[int, list[tuple[int, str]]]:
        table: dict[int, list[tuple[int, str]]] = {}
        for here in self.directed.values():
            table[here.id] = sorted((nxt.id, classify_turn(here.end_heading, nxt.start_heading))
                                    for nxt in self.directed.values() if nxt.start == here.end)
        return table

    def turn_between(self, from_id: int, to_id: int) -> str:
        """The turn at the intersection between two consecutive directed hallways."""
        for nxt, turn in self.successors(from_id):
            if nxt == to_id:
                return turn
        raise MapError(f"{self.source}: hallway {to_id} does not leave the end of hallway {from_id}")

    def intersection_radius(self, intersection_id: int) -> float:
        """Half-size of the square intersection area: half the widest adjoining hallway."""
        widths = [h.width for h in self.hallways if intersection_id in (h.start, h.end)]
        return max(widths) / 2.0

    def degree(self, intersection_id: int) -> int:
        return sum((h.start == intersection_id) + (h.end == intersection_id) for h in self.hallways)

    def resolve(self, dest: str | int) -> tuple[int, float | None]:
        """A destination (directed ID or place name) as (directed ID, fraction or None=end)."""
        text = str(dest).strip()
        if text.isdigit():
            hid = int(text)
            if hid not in self.directed:
                raise MapError(f"unknown hallway {hid} in map {self.name!r} "
                               f"(known: {min(self.directed)}..{max(self.directed)})")
            return hid, None
        if text in self.places:
            place = self.places[text]
            return place.hallway, place.at
        known = ", ".join(sorted(self.places)) or "none"
        raise MapError(f"unknown destination {text!r}: not a hallway ID or place of map {self.name!r} "
                       f"(places: {known})")

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form (also what the offboard serves on ``hallnav/map``)."""
        out = self._topology()
        if self.blocks_given:
            out["blocks"] = {"length": self.block_m,
                             "cuts": [{"hallway": h, "at": list(c)} for h, c in sorted(self.block_cuts.items())]}
        if self.access_points:
            out["access_points"] = [{"id": a.id, "xy": list(a.xy), "tx_power_dbm": a.tx_power_dbm}
                                    for a in self.access_points]
        return out

    def _topology(self) -> dict[str, Any]:
        return {
            "map": self.name,
            "intersections": [{"id": i.id, "xy": list(i.xy)} for i in self.intersections.values()],
            "hallways": [
                {"ids": list(h.ids), "from": h.start, "to": h.end, "width": h.width,
                 **({"via": [list(p) for p in h.via]} if h.via else {})}
                for h in self.hallways
            ],
            "places": [{"name": p.name, "hallway": p.hallway, "at": p.at} for p in self.places.values()],
        }


def turn_angle_deg(m: Map, from_id: int, to_id: int) -> float:
    """Signed turn (degrees, + = left) from the end of one directed hallway onto the start of the next."""
    a, b = m.directed[from_id].end_heading, m.directed[to_id].start_heading
    return math.degrees(math.atan2(math.sin(b - a), math.cos(b - a)))


def turn_collisions(m: Map) -> list[str]:
    """Junctions where two exits from one incoming hallway get the same turn class, one line each.

    The route says "left" or "straight" at an intersection; where two exits share
    that class the word alone does not say which one is meant. Not an error: the
    edge turns toward the next hallway's own heading, so such a route still
    drives, but a person (or a log) reading the turn names cannot tell those
    exits apart.
    """
    out = []
    for here in sorted(m.directed):
        by_turn: dict[str, list[int]] = {}
        for nxt, turn in m.successors(here):
            by_turn.setdefault(turn, []).append(nxt)
        for turn in TURNS:
            exits = by_turn.get(turn, [])
            if len(exits) < 2:
                continue
            listed = " and ".join(f"{nxt} ({turn_angle_deg(m, here, nxt):+.0f} deg)" for nxt in exits)
            both = "both" if len(exits) == 2 else "all"
            out.append(f"intersection {m.directed[here].end}: from hallway {here}, exits {listed} are {both} "
                       f"'{turn}'; the edge steers by each exit's heading, so routes still work, but the turn "
                       "name alone does not tell them apart")
    return out


def _fail(source: str, line: int | None, message: str) -> MapError:
    where = f"{source}:{line}" if line else source
    return MapError(f"{where}: {message}")


def _number(value: Any, what: str, source: str, line: int) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _fail(source, line, f"{what} must be a number, got {value!r}")
    return float(value)


def _integer(value: Any, what: str, source: str, line: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise _fail(source, line, f"{what} must be an integer, got {value!r}")
    return value


def _point(value: Any, what: str, source: str, line: int) -> tuple[float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise _fail(source, line, f"{what} must be [x, y] in metres, got {value!r}")
    return (_number(value[0], what, source, line), _number(value[1], what, source, line))


def _check_keys(entry: Any, allowed: set[str], required: set[str], what: str, source: str) -> int:
    line = getattr(entry, "line", 0)
    if not isinstance(entry, dict):
        raise _fail(source, line, f"each {what} must be a mapping, got {entry!r}")
    unknown = set(entry) - allowed
    if unknown:
        raise _fail(source, line,
                    f"unknown key {sorted(unknown)[0]!r} in {what} (expected: {', '.join(sorted(allowed))})")
    missing = required - set(entry)
    if missing:
        raise _fail(source, line, f"{what} is missing {sorted(missing)[0]!r}")
    return line


def parse_map(data: Any, source: str = "<map>") -> Map:
    """Validate parsed YAML (``_LineDict`` for line numbers, or plain dicts) into a ``Map``."""
    if not isinstance(data, dict):
        raise _fail(source, None, "a map file must be a mapping with keys map, intersections, hallways, places")
    _check_keys(data, {"map", "intersections", "hallways", "places", "occupancy", "blocks", "access_points"},
                {"map", "intersections", "hallways"}, "map", source)
    name = data["map"]
    if not isinstance(name, str) or not name:
        raise _fail(source, getattr(data, "line", 1), f"'map' must be a non-empty name, got {name!r}")

    intersections: dict[int, Intersection] = {}
    if not isinstance(data["intersections"], list) or not data["intersections"]:
        raise _fail(source, getattr(data, "line", 1), "'intersections' must be a non-empty list")
    for entry in data["intersections"]:
        line = _check_keys(entry, {"id", "xy"}, {"id", "xy"}, "intersection", source)
        iid = _integer(entry["id"], "intersection id", source, line)
        if iid in intersections:
            raise _fail(source, line, f"duplicate intersection id {iid}")
        intersections[iid] = Intersection(iid, _point(entry["xy"], "intersection xy", source, line))

    hallways: list[Hallway] = []
    directed: dict[int, DirectedHallway] = {}
    if not isinstance(data["hallways"], list) or not data["hallways"]:
        raise _fail(source, getattr(data, "line", 1), "'hallways' must be a non-empty list")
    for index, entry in enumerate(data["hallways"]):
        line = _check_keys(entry, {"ids", "from", "to", "width", "via"}, {"ids", "from", "to", "width"},
                           "hallway", source)
        ids = entry["ids"]
        if not isinstance(ids, list) or len(ids) != 2:
            raise _fail(source, line, f"hallway ids must be two directed IDs [from->to, to->from], got {ids!r}")
        ids_t = (_integer(ids[0], "hallway id", source, line), _integer(ids[1], "hallway id", source, line))
        for hid in ids_t:
            if not MIN_ID <= hid <= MAX_ID:
                raise _fail(source, line, f"hallway id {hid} out of range {MIN_ID}..{MAX_ID}")
            if hid in directed or ids_t[0] == ids_t[1]:
                raise _fail(source, line, f"directed hallway id {hid} is used twice")
        start = _integer(entry["from"], "hallway 'from'", source, line)
        end = _integer(entry["to"], "hallway 'to'", source, line)
        for iid in (start, end):
            if iid not in intersections:
                raise _fail(source, line, f"hallway {ids_t[0]}/{ids_t[1]} names unknown intersection {iid}")
        if start == end:
            raise _fail(source, line, f"hallway {ids_t[0]}/{ids_t[1]} starts and ends at intersection {start}")
        width = _number(entry["width"], "hallway width", source, line)
        if not 0.5 <= width <= 20.0:
            raise _fail(source, line, f"hallway width {width} m out of range 0.5..20")
        via_raw = entry.get("via") or []
        if not isinstance(via_raw, list):
            raise _fail(source, line, f"hallway 'via' must be a list of [x, y] points, got {via_raw!r}")
        via = tuple(_point(p, "via point", source, line) for p in via_raw)
        hallway = Hallway(ids_t, start, end, width, via)
        pts = np.array([intersections[start].xy, *via, intersections[end].xy], dtype=float)
        if np.any(np.linalg.norm(np.diff(pts, axis=0), axis=1) < 1e-6):
            raise _fail(source, line, f"hallway {ids_t[0]}/{ids_t[1]} has two coincident points")
        directed[ids_t[0]] = DirectedHallway(ids_t[0], ids_t[1], start, end, width, pts, index)
        directed[ids_t[1]] = DirectedHallway(ids_t[1], ids_t[0], end, start, width, pts[::-1].copy(), index)
        hallways.append(hallway)

    places: dict[str, Place] = {}
    for entry in data.get("places") or []:
        line = _check_keys(entry, {"name", "hallway", "at"}, {"name", "hallway", "at"}, "place", source)
        pname = entry["name"]
        if not isinstance(pname, str) or not pname or pname.isdigit():
            raise _fail(source, line, f"place name must be a non-numeric string, got {pname!r}")
        if pname in places:
            raise _fail(source, line, f"duplicate place {pname!r}")
        hid = _integer(entry["hallway"], "place hallway", source, line)
        if hid not in directed:
            raise _fail(source, line, f"place {pname!r} names unknown hallway {hid}")
        at = _number(entry["at"], "place 'at'", source, line)
        if not 0.0 <= at <= 1.0:
            raise _fail(source, line, f"place {pname!r}: 'at' must be a fraction 0..1, got {at}")
        places[pname] = Place(pname, hid, at)

    block_m, cuts = _blocks(data, directed, source)
    result = Map(name, intersections, hallways, directed, places, source, _occupancy(data, source),
                 block_m, cuts, _access_points(data, source), "blocks" in data)
    _check_connected(result, data, source)
    return result


def _blocks(data: Any, directed: dict[int, DirectedHallway], source: str) -> tuple[float, dict[int, tuple]]:
    """The ``blocks`` key: a default length and explicit boundaries per directed hallway."""
    value = data.get("blocks")
    if value is None:
        return DEFAULT_BLOCK_M, {}
    line = _check_keys(value, {"length", "cuts"}, set(), "blocks", source) or _key_line(data, "blocks")
    length = _number(value.get("length", DEFAULT_BLOCK_M), "blocks length", source, line)
    if not BLOCK_M_RANGE[0] <= length <= BLOCK_M_RANGE[1]:
        raise _fail(source, line, f"blocks length {length} m out of range {BLOCK_M_RANGE[0]}..{BLOCK_M_RANGE[1]}")
    cuts: dict[int, tuple[float, ...]] = {}
    raw = value.get("cuts") or []
    if not isinstance(raw, list):
        raise _fail(source, line, f"blocks 'cuts' must be a list of {{hallway, at}}, got {raw!r}")
    for entry in raw:
        eline = _check_keys(entry, {"hallway", "at"}, {"hallway", "at"}, "blocks cut", source) or line
        hid = _integer(entry["hallway"], "blocks cut hallway", source, eline)
        if hid not in directed:
            raise _fail(source, eline, f"blocks cut names unknown hallway {hid}")
        if hid in cuts:
            raise _fail(source, eline, f"blocks cuts for hallway {hid} are given twice")
        at = entry["at"]
        if not isinstance(at, list):
            raise _fail(source, eline, f"blocks cut 'at' must be a list of metres, got {at!r}")
        points = [_number(a, "blocks cut", source, eline) for a in at]
        length_h = directed[hid].length
        if any(not 0.0 < a < length_h for a in points) or points != sorted(set(points)):
            raise _fail(source, eline, f"blocks cuts of hallway {hid} must rise strictly inside "
                                       f"0..{length_h:.2f} m, got {points}")
        cuts[hid] = tuple(points)
    return length, cuts


def _access_points(data: Any, source: str) -> tuple[AccessPoint, ...]:
    raw = data.get("access_points")
    if raw is None:
        return ()
    if not isinstance(raw, list):
        raise _fail(source, _key_line(data, "access_points"),
                    f"'access_points' must be a list of {{id, xy, tx_power_dbm}}, got {raw!r}")
    out: list[AccessPoint] = []
    for entry in raw:
        line = _check_keys(entry, {"id", "xy", "tx_power_dbm"}, {"id", "xy"}, "access point", source)
        aid = entry["id"]
        if not isinstance(aid, str) or not aid or len(aid) > 32:
            raise _fail(source, line, f"access point id must be a name of 1..32 characters, got {aid!r}")
        if any(a.id == aid for a in out):
            raise _fail(source, line, f"duplicate access point {aid!r}")
        power = _number(entry.get("tx_power_dbm", 20.0), "access point tx_power_dbm", source, line)
        if not -10.0 <= power <= 36.0:
            raise _fail(source, line, f"access point {aid!r}: tx_power_dbm {power} out of range -10..36")
        out.append(AccessPoint(aid, _point(entry["xy"], "access point xy", source, line), power))
    return tuple(out)


def _occupancy(data: Any, source: str) -> Path | None:
    """The ``occupancy`` key's map_server YAML, checked to exist and parse (its image is read later)."""
    if "occupancy" not in data:
        return None
    value = data["occupancy"]
    line = _key_line(data, "occupancy")
    if not isinstance(value, str) or not value:
        raise _fail(source, line, f"'occupancy' must be a map_server YAML file name, got {value!r}")
    path = Path(source).parent / value
    try:
        occupancy_grid.read_spec(path)
    except occupancy_grid.OccupancyError as exc:
        raise _fail(source, line, f"occupancy: {exc}") from None
    return path


def _key_line(data: Any, key: str) -> int:
    """The line of a top-level key (the mapping's own line where it is not known)."""
    return getattr(data, "key_lines", {}).get(key, getattr(data, "line", 0))


def _check_connected(m: Map, data: Any, source: str) -> None:
    """Every hallway must be reachable from every other (U-turns at intersections allowed)."""
    used = {i for h in m.hallways for i in (h.start, h.end)}
    for iid in m.intersections:
        if iid not in used:
            line = next((getattr(e, "line", 0) for e in data["intersections"] if e.get("id") == iid), 0)
            raise _fail(source, line, f"intersection {iid} has no hallway")
    seen = {m.hallways[0].start}
    frontier = [m.hallways[0].start]
    while frontier:
        here = frontier.pop()
        for h in m.hallways:
            for a, b in ((h.start, h.end), (h.end, h.start)):
                if a == here and b not in seen:
                    seen.add(b)
                    frontier.append(b)
    for index, h in enumerate(m.hallways):
        if h.start not in seen:
            line = getattr(data["hallways"][index], "line", 0)
            raise _fail(source, line,
                        f"hallway {h.ids[0]}/{h.ids[1]} is unreachable from hallway {m.hallways[0].ids[0]}")


def load_map(path: str | Path) -> Map:
    """Load and validate a map file; raises ``MapError`` naming the line at fault."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise MapError(f"{path}: cannot read map file ({exc.strerror})") from None
    try:
        data = yaml.load(text, Loader=_LineLoader)  # safe: _LineLoader is a SafeLoader subclass
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark else None
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise _fail(str(path), line, f"not valid YAML: {problem}") from None
    return parse_map(data, str(path))


def default_map_path() -> Path:
    """The map shipped in deploy/maps/ (the source tree's, or the wheel's installed copy)."""
    candidate = paths.shipped("deploy/maps/default.yaml")
    if candidate.exists():
        return candidate
    raise MapError(f"default map {candidate} not found; pass --map FILE")

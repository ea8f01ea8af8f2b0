"""Things in the world that are not walls: pedestrians (walking, standing), tables and chairs.

Every actor is a vertical cylinder for rendering and collision (``xy``, ``radius``,
``height``, ``kind``); the renderer draws each kind with its own profile and the
semantic buffer marks people as SEM_PERSON and furniture as SEM_OBJECT, so they
cut the driveable boundary exactly where they stand.

Walkers follow hallway centrelines at a lateral offset and pick a random
onward hallway at each intersection; they stop (and wait) when something is in
their way within a short look-ahead, so they never walk through the robot.

Furniture always leaves a way through: a table group is placed only where
every hallway cross-section near it keeps a free gap of ``min_passage_m``
between the walkway edges and all furniture already there (tables several
groups apart may form a slalom, as long as each cross-section has its gap).
Two groups also keep ``min_passage_m`` between each other, surface to surface:
a slalom's diagonal gap is no cross-section. A pedestrian who stands for good
obeys the same rules (a walker moves on).
``block_hallway`` is the deliberate exception: a row of tables across the
whole width, for scenarios where a hallway must be found impassable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hallnav.sim.world import World

_SHIRTS = [(200, 40, 40), (40, 70, 160), (230, 230, 230), (30, 30, 30), (60, 140, 60), (240, 200, 40),
           (120, 60, 140), (240, 130, 40), (90, 90, 100), (20, 150, 170), (200, 120, 150), (150, 110, 70)]
_TROUSERS = [(40, 50, 90), (30, 30, 35), (90, 80, 70), (150, 140, 120), (60, 70, 60), (120, 30, 30), (200, 200, 190)]
_SKIN = [(240, 200, 170), (210, 160, 120), (170, 120, 80), (120, 80, 55), (90, 60, 40)]
_HAIR = [(30, 25, 20), (80, 50, 30), (180, 150, 90), (120, 120, 120), (50, 35, 25)]


@dataclass(eq=False)  # identity, not field equality: fields hold numpy arrays
class Pedestrian:
    """A person: a cylinder with legs, torso and head; walks along hallways or stands."""

    xy: np.ndarray
    heading: float
    speed: float  # m/s when walking
    radius: float
    height: float
    shirt: tuple[int, int, int]
    trousers: tuple[int, int, int]
    skin: tuple[int, int, int]
    hair: tuple[int, int, int]
    walking: bool = True
    hallway: int | None = None  # directed hallway being followed
    s: float = 0.0
    lateral: float = 0.0
    waiting: float = 0.0
    blocked: int = 0  # consecutive times it had to wait; it turns back after a few
    kind: str = "person"

    @property
    def colours(self) -> dict:
        return {"shirt": self.shirt, "trousers": self.trousers, "skin": self.skin, "hair": self.hair}


@dataclass
class StaticObstacle:
    """A table, chair or pillar; never moves."""

    xy: np.ndarray
    radius: float
    height: float
    kind: str  # "table" | "chair" | "pillar"
    colour: tuple[int, int, int] = (120, 90, 60)
    heading: float = 0.0  # chairs: the direction the seat faces (backrest opposite)


def random_pedestrian(rng: np.random.Generator, xy, heading: float, walking: bool = True) -> Pedestrian:
    child = rng.random() < 0.1
    height = float(rng.uniform(1.05, 1.35) if child else rng.uniform(1.55, 1.95))
    radius = float(rng.uniform(0.16, 0.2) if child else rng.uniform(0.2, 0.3))
    def pick(items):
        base = np.array(items[int(rng.integers(len(items)))])
        return tuple(int(c) for c in np.clip(base + rng.integers(-20, 21, 3), 0, 255))

    return Pedestrian(np.asarray(xy, float).copy(), float(heading), float(rng.uniform(0.7, 1.5)), radius, height,
                      pick(_SHIRTS), pick(_TROUSERS), pick(_SKIN), pick(_HAIR), walking)


def _gaps(d, samples: np.ndarray, xy: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """The widest free gap (m) across directed hallway ``d`` at each arclength of ``samples``: the cross-section
    is the segment of half-width ``d.width / 2`` along the normal, and each disc (``xy``, ``radius``) that the
    segment's line cuts blocks its chord."""
    half = d.width / 2
    out = np.empty(len(samples))
    for k, s in enumerate(samples):
        p, h = d.point_at(float(s)), d.heading_at(float(s))
        u = np.array([math.cos(h), math.sin(h)])
        rel = xy - p
        along, lat = rel @ u, rel @ np.array([-u[1], u[0]])
        cut = np.abs(along) < radius
        chord = np.sqrt(radius[cut] ** 2 - along[cut] ** 2)
        edge, best = -half, 0.0
        for a, b in sorted(zip((lat[cut] - chord).tolist(), (lat[cut] + chord).tolist())):
            if a > edge:
                best = max(best, min(a, half) - edge)
            edge = max(edge, b)
            if edge >= half:
                break
        out[k] = max(best, half - edge)
    return out


def _cut_events(d, xy: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Arclengths of directed hallway ``d`` where the cross-section line begins to cut, is at the centre of, and
    stops cutting each disc that lies within the hallway's width (segment by segment, so bends count)."""
    out = []
    if len(xy) == 0:
        return np.zeros(0)
    for i in range(len(d.polyline) - 1):
        a, b = d.polyline[i], d.polyline[i + 1]
        seg = float(np.hypot(*(b - a)))
        u = (b - a) / seg
        rel = xy - a
        along, lat = rel @ u, rel @ np.array([-u[1], u[0]])
        inside = np.abs(lat) <= d.width / 2 + radius
        for t in (along - radius + 1e-3, along, along + radius - 1e-3):
            keep = inside & (t >= 0.0) & (t <= seg)
            out.append(d.cumulative[i] + t[keep])
    return np.concatenate(out)


class Crowd:
    """All pedestrians and furniture of a simulation, stepped in lockstep with the robot."""

    def __init__(self, world: World, rng: np.random.Generator | None = None, n: int = 8, standing_fraction: float = 0.3,
                 furniture: int = 6, min_passage_m: float = 1.2):
        """``min_passage_m``: the free gap furniture must leave across a hallway (default 1.2 m: the
        robot's 0.6 m body in its 0.9 m safety corridor, plus room to steer)."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise ValueError(f"pedestrian count must be a non-negative integer, got {n!r}")
        if isinstance(furniture, bool) or not isinstance(furniture, (int, np.integer)) or furniture < 0:
            raise ValueError(f"furniture count must be a non-negative integer, got {furniture!r}")
        if not 0.0 <= standing_fraction <= 1.0:
            raise ValueError(f"standing_fraction must be in 0..1, got {standing_fraction!r}")
        if isinstance(min_passage_m, bool) or not isinstance(min_passage_m, (int, float)) \
                or not math.isfinite(min_passage_m) or min_passage_m < 0:
            raise ValueError(f"min_passage_m must be a non-negative number of metres, got {min_passage_m!r}")
        self.min_passage_m = float(min_passage_m)
        self.world = world
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.pedestrians: list[Pedestrian] = []
        self.static: list[StaticObstacle] = []
        self._ids = sorted(world.map.directed)
        for _ in range(int(furniture)):
            self._place_furniture_group()
        for _ in range(int(n)):
            self.spawn_random(walking=self.rng.random() >= standing_fraction)

    # -- spawning --------------------------------------------------------------

    def _random_spot(self, radius: float, tries: int = 50):
        m = self.world.map
        for _ in range(tries):
            hid = self._ids[int(self.rng.integers(len(self._ids)))]
            d = m.directed[hid]
            s = float(self.rng.uniform(0.1, 0.9) * d.length)
            lat = float(self.rng.uniform(-1, 1) * max(0.0, d.width / 2 - radius - 0.1))
            p = d.point_at(s) + lat * np.array([-math.sin(d.heading_at(s)), math.cos(d.heading_at(s))])
            if self._clear(p, radius):
                return hid, s, lat, p
        return None

    def _clear(self, p, radius: float, ignore=None, wall_radius: float | None = None) -> bool:
        """Nothing within ``radius`` (+5 cm to other actors); ``wall_radius``: the distance the walls need."""
        if not self.world.is_free(p, radius if wall_radius is None else wall_radius):
            return False
        for ob in self.obstacles():
            if ob is ignore:
                continue
            if math.hypot(p[0] - ob.xy[0], p[1] - ob.xy[1]) < radius + ob.radius + 0.05:
                return False
        return True

    def spawn_random(self, walking: bool = True) -> Pedestrian | None:
        """Add a pedestrian at a random free spot on a random hallway."""
        spot = self._random_spot(0.3)
        if spot is None:
            return None
        hid, s, lat, p = spot
        if not walking:  # someone who stands for good is furniture to the passage rule
            for _ in range(20):
                if self._keeps_passage([(p, 0.3)]):
                    break
                spot = self._random_spot(0.3)
                if spot is None:
                    return None
                hid, s, lat, p = spot
            else:
                return None
        d = self.world.map.directed[hid]
        heading = d.heading_at(s) if walking else float(self.rng.uniform(-math.pi, math.pi))
        ped = random_pedestrian(self.rng, p, heading, walking)
        ped.hallway, ped.s, ped.lateral = hid, s, lat
        self.pedestrians.append(ped)
        return ped

    def spawn_in_front_of(self, pose, distance: float, lateral: float = 0.0, walking: bool = False,
                          radius: float | None = None, height: float | None = None) -> Pedestrian:
        """A pedestrian ``distance`` m ahead of ``pose`` (and ``lateral`` m to its left), facing the robot."""
        x, y, th = (float(v) for v in pose)
        if not (math.isfinite(distance) and distance > 0):
            raise ValueError(f"distance must be a positive number of metres, got {distance!r}")
        p = np.array([x + distance * math.cos(th) - lateral * math.sin(th),
                      y + distance * math.sin(th) + lateral * math.cos(th)])
        ped = random_pedestrian(self.rng, p, th + math.pi, walking)
        if radius is not None:
            ped.radius = float(radius)
        if height is not None:
            ped.height = float(height)
        info = self.world.locate((p[0], p[1], th + math.pi))
        if info.hallway is not None:
            ped.hallway, ped.s, ped.lateral = info.hallway, float(info.s), float(info.lateral)
        else:
            ped.walking = False
        self.pedestrians.append(ped)
        return ped

    def add_static(self, xy, kind: str = "table", radius: float | None = None, height: float | None = None,
                   colour=None, heading: float = 0.0) -> StaticObstacle:
        """Place a table, chair or pillar."""
        defaults = {"table": (0.45, 0.76), "chair": (0.25, 0.9), "pillar": (0.2, 3.5)}
        if kind not in defaults:
            raise ValueError(f"unknown static obstacle kind {kind!r} (expected: {', '.join(defaults)})")
        r0, h0 = defaults[kind]
        colour = colour or tuple(int(c) for c in self.rng.integers(40, 220, 3))
        ob = StaticObstacle(np.asarray(xy, float).copy(), float(radius or r0), float(height or h0), kind, colour,
                            heading)
        self.static.append(ob)
        return ob

    def _place_furniture_group(self) -> None:
        """A table with two or three chairs near a hallway edge, leaving a passage of ``min_passage_m``."""
        m = self.world.map
        wide = [hid for hid in self._ids if m.directed[hid].width >= 3.0]
        if not wide:
            return
        # First with the walls' full margin (the placements every existing world was drawn with), then, if
        # 20 tries found nothing, with 5 cm of slack: along a slanted hallway the raster's staircase
        # under-reports the clearance by up to a cell, so the full margin fails everywhere there.
        for wall_slack in (0.0, 0.05):
            if self._try_furniture_group(wide, wall_slack):
                return

    def _try_furniture_group(self, wide: list[int], wall_slack: float) -> bool:
        m = self.world.map
        for _ in range(20):
            hid = wide[int(self.rng.integers(len(wide)))]
            d = m.directed[hid]
            s = float(self.rng.uniform(0.2, 0.8) * d.length)
            r = float(self.rng.uniform(0.35, 0.5))
            lat = d.width / 2 - r - 0.35
            h = d.heading_at(s)
            n = np.array([-math.sin(h), math.cos(h)])
            c = d.point_at(s) + lat * n
            # Not in a junction's mouth: there another hallway's walls narrow the way, which the
            # cross-sections of this one do not see.
            if min(s - m.intersection_radius(d.start), d.length - m.intersection_radius(d.end) - s) < r + 1.5:
                continue
            if not self._clear(c, r + 0.35, wall_radius=r + 0.35 - wall_slack):
                continue
            colour = tuple(int(v) for v in self.rng.integers(60, 230, 3))
            height = float(self.rng.uniform(0.72, 0.78))
            chair_colour = tuple(int(v) for v in self.rng.integers(30, 230, 3))
            # Chairs on the wall side, then along the hallway, then (a third) on the side toward the
            # hallway's middle, which leaves about 1.2 m of a 3 m hallway free (the demo's chair test).
            chairs = []
            for k in range(int(self.rng.integers(2, 4))):
                a = h + (k - 1) * math.pi / 2 + math.pi
                p = c + (r + 0.22) * np.array([math.cos(a), math.sin(a)])
                if self.world.is_free(p, 0.2):
                    chairs.append((p, a + math.pi))
            if not self._keeps_passage([(c, r), *((p, 0.22) for p, _ in chairs)]):
                continue
            self.add_static(c, "table", r, height, colour)
            for p, facing in chairs:
                self.add_static(p, "chair", 0.22, 0.88, chair_colour, heading=facing)
            return True
        return False

    def block_hallway(self, hallway_id: int, s_m: float) -> list[StaticObstacle]:
        """A row of tables across the full width of a hallway at arclength ``s_m``: nothing gets past.

        For scenarios that need an impassable hallway (the edge should report it
        blocked). The row must lie between the hallway's intersection squares,
        which are wider than the hallway; pedestrians standing in it are removed.
        Draws nothing from the crowd's random stream.
        """
        m = self.world.map
        if hallway_id not in m.directed:
            raise ValueError(f"unknown hallway {hallway_id} (map {m.name!r} has {min(m.directed)}..{max(m.directed)})")
        d = m.directed[hallway_id]
        lo = m.intersection_radius(d.start) + 0.5
        hi = d.length - m.intersection_radius(d.end) - 0.5
        if isinstance(s_m, bool) or not isinstance(s_m, (int, float)) or not lo <= s_m <= hi:
            raise ValueError(f"s_m must be {lo:.1f}..{hi:.1f} m along hallway {hallway_id} (outside its "
                             f"intersection squares), got {s_m!r}")
        count = max(2, math.ceil(d.width / 0.8))
        step = d.width / count
        radius = step / 2 + 0.05  # neighbours overlap, and the outer ones reach into the walls
        h = d.heading_at(s_m)
        n = np.array([-math.sin(h), math.cos(h)])
        base = d.point_at(s_m)
        row = [self.add_static(base + (-d.width / 2 + (k + 0.5) * step) * n, "table", radius, 0.76,
                               (200, 60, 40), heading=h) for k in range(count)]
        self.pedestrians = [p for p in self.pedestrians
                            if all(math.hypot(*(p.xy - ob.xy)) >= p.radius + ob.radius for ob in row)]
        return row

    def passage_width(self, hallway_id: int, s_m: float) -> float:
        """The widest free gap (m) across a directed hallway at arclength ``s_m``, between its walkway
        edges and what never moves (furniture, standing pedestrians; walkers do not count)."""
        d = self.world.map.directed[hallway_id]
        xy, radius = self._static_arrays([])
        return float(_gaps(d, np.array([float(s_m)]), xy, radius)[0])

    def _standing(self) -> list:
        """Everything that never moves: the furniture, and pedestrians who stand for good."""
        return [*self.static, *(p for p in self.pedestrians if not p.walking)]

    def _static_arrays(self, extra) -> tuple[np.ndarray, np.ndarray]:
        discs = [(ob.xy, ob.radius) for ob in self._standing()] + list(extra)
        if not discs:
            return np.zeros((0, 2)), np.zeros(0)
        return np.array([p for p, _ in discs], float), np.array([r for _, r in discs], float)

    def _keeps_passage(self, group) -> bool:
        """Whether every cross-section, of every hallway, near the discs of ``group`` ((xy, radius) pairs)
        keeps a gap of ``min_passage_m`` with the group and all furniture already placed."""
        m = self.world.map
        xy, radius = self._static_arrays(group)
        fixed = len(xy) - len(group)
        gxy, grad = xy[fixed:], radius[fixed:]
        if fixed:  # a way between two groups a little apart along the hallway is no cross-section: measure it
            apart = np.hypot(gxy[:, None, 0] - xy[None, :fixed, 0], gxy[:, None, 1] - xy[None, :fixed, 1])
            if np.any(apart - grad[:, None] - radius[None, :fixed] < self.min_passage_m):
                return False
        for hall in m.hallways:
            d = m.directed[hall.ids[0]]
            mine = _cut_events(d, gxy, grad)
            if len(mine) == 0:
                continue
            lo, hi = max(0.0, float(mine.min()) - 0.3), min(d.length, float(mine.max()) + 0.3)
            # Every 0.1 m, plus where any disc's cut begins, ends or is widest, plus the midpoints: a window
            # where two discs narrow the passage together can be shorter than the step, and between two
            # such events the narrowest point lies inside (the gap is convex there).
            events = _cut_events(d, xy, radius)
            samples = np.unique(np.concatenate([np.arange(lo, hi, 0.1), [hi], events[(events >= lo) & (events <= hi)]]))
            samples = np.concatenate([samples, (samples[1:] + samples[:-1]) / 2])
            if float(np.min(_gaps(d, samples, xy, radius))) < self.min_passage_m - 1e-9:
                return False
        return True

    # -- simulation ------------------------------------------------------------

    def obstacles(self) -> list:
        """Everything the renderer draws and the body collides with (pedestrians + furniture)."""
        return [*self.static, *self.pedestrians]

    def step(self, dt: float, avoid=()) -> None:
        """Advance walkers by ``dt`` seconds; ``avoid``: extra (xy, radius) discs they must not enter (the robot)."""
        if not (math.isfinite(dt) and dt >= 0):
            raise ValueError(f"dt must be a non-negative number of seconds, got {dt!r}")
        m = self.world.map
        for ped in self.pedestrians:
            if not ped.walking or ped.hallway is None:
                continue
            if ped.waiting > 0:
                ped.waiting = max(0.0, ped.waiting - dt)
                continue
            d = m.directed[ped.hallway]
            s_new = ped.s + ped.speed * dt
            hid = ped.hallway
            if s_new >= d.length:
                options = [n for n, turn in m.successors(hid) if turn != "back"] or [d.reverse_id]
                hid = options[int(self.rng.integers(len(options)))]
                s_new -= d.length
                d = m.directed[hid]
                s_new = min(s_new, d.length)
                limit = max(0.0, d.width / 2 - ped.radius - 0.1)
                ped.lateral = float(np.clip(ped.lateral, -limit, limit))
            h = d.heading_at(s_new)
            p = d.point_at(s_new) + ped.lateral * np.array([-math.sin(h), math.cos(h)])
            look = p + 0.4 * np.array([math.cos(h), math.sin(h)])
            blocked = any(math.hypot(look[0] - a[0], look[1] - a[1]) < r + ped.radius for a, r in avoid)
            blocked = blocked or any(math.hypot(p[0] - a[0], p[1] - a[1]) < r + ped.radius for a, r in avoid)
            crowded = False
            if not blocked:
                for other in self.obstacles():
                    if other is ped:
                        continue
                    if math.hypot(p[0] - other.xy[0], p[1] - other.xy[1]) < ped.radius + other.radius + 0.02:
                        dx = np.asarray(other.xy) - ped.xy
                        if dx[0] * math.cos(h) + dx[1] * math.sin(h) > 0:  # only yield to what is ahead
                            blocked = crowded = True
                            break
            if blocked:
                ped.waiting = float(self.rng.uniform(0.3, 1.0))
                ped.blocked += 1
                if ped.blocked >= 5:  # stuck behind something: walk back the other way
                    back = m.directed[ped.hallway]
                    ped.hallway, ped.s, ped.lateral = back.reverse_id, back.length - ped.s, -ped.lateral
                    ped.heading += math.pi
                    ped.blocked = 0
                    continue
                if crowded:  # sidestep so two walkers facing each other do not wait forever
                    limit = max(0.0, d.width / 2 - ped.radius - 0.1)
                    ped.lateral = float(np.clip(ped.lateral + self.rng.choice([-0.4, 0.4]), -limit, limit))
                continue
            ped.hallway, ped.s, ped.xy, ped.heading = hid, s_new, p, h
            ped.blocked = 0

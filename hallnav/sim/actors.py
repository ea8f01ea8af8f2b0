"""Things in the world that are not walls: pedestrians (walking, standing), tables and chairs.

Every actor is a vertical cylinder for rendering and collision (``xy``, ``radius``,
``height``, ``kind``); the renderer draws each kind with its own profile and the
semantic buffer marks people as SEM_PERSON and furniture as SEM_OBJECT, so they
cut the driveable boundary exactly where they stand.

Walkers follow hallway centrelines at a lateral offset and pick a random
onward hallway at each intersection; they stop (and wait) when something is in
their way within a short look-ahead, so they never walk through the robot.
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


class Crowd:
    """All pedestrians and furniture of a simulation, stepped in lockstep with the robot."""

    def __init__(self, world: World, rng: np.random.Generator | None = None, n: int = 8, standing_fraction: float = 0.3,
                 furniture: int = 6):
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise ValueError(f"pedestrian count must be a non-negative integer, got {n!r}")
        if isinstance(furniture, bool) or not isinstance(furniture, (int, np.integer)) or furniture < 0:
            raise ValueError(f"furniture count must be a non-negative integer, got {furniture!r}")
        if not 0.0 <= standing_fraction <= 1.0:
            raise ValueError(f"standing_fraction must be in 0..1, got {standing_fraction!r}")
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

    def _clear(self, p, radius: float, ignore=None) -> bool:
        if not self.world.is_free(p, radius):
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
        """A table with two or three chairs near a hallway edge, leaving most of the width free."""
        m = self.world.map
        wide = [hid for hid in self._ids if m.directed[hid].width >= 3.0]
        if not wide:
            return
        for _ in range(20):
            hid = wide[int(self.rng.integers(len(wide)))]
            d = m.directed[hid]
            s = float(self.rng.uniform(0.2, 0.8) * d.length)
            r = float(self.rng.uniform(0.35, 0.5))
            lat = d.width / 2 - r - 0.35
            h = d.heading_at(s)
            n = np.array([-math.sin(h), math.cos(h)])
            c = d.point_at(s) + lat * n
            if not self._clear(c, r + 0.35):
                continue
            colour = tuple(int(v) for v in self.rng.integers(60, 230, 3))
            self.add_static(c, "table", r, float(self.rng.uniform(0.72, 0.78)), colour)
            chair_colour = tuple(int(v) for v in self.rng.integers(30, 230, 3))
            # Chairs on the wall side, then along the hallway, then (a third) on the side toward the
            # hallway's middle, which leaves about 1.2 m of a 3 m hallway free (the demo's chair test).
            for k in range(int(self.rng.integers(2, 4))):
                a = h + (k - 1) * math.pi / 2 + math.pi
                p = c + (r + 0.22) * np.array([math.cos(a), math.sin(a)])
                if self.world.is_free(p, 0.2):
                    self.add_static(p, "chair", 0.22, 0.88, chair_colour, heading=a + math.pi)
            return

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

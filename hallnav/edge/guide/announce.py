"""What the guide says, and when (pure: the clock is passed in).

Every frame ``Announcer.offer`` takes what could be said -- paper B's phrases for the
floor and the nearest obstacle, the route's turns and arrival, the safety stops -- and
``Announcer.next`` gives at most one line to speak:

- priorities, most urgent first: stop > obstacle > turn > distance > progress
  (``ANNOUNCE_KINDS``), in the order offered within a kind; a waiting line is replaced by a
  newer one of its slot (its kind; a distance's side), and one waiting longer than its
  kind's ``STALE_S`` is dropped (a distance half a minute old is wrong);
- a minimum interval between two lines (``min_interval_s``) so it never floods; a stop
  does not wait for it;
- no line is said again within ``repeat_s`` of saying it (de-duplication), and the floor
  and obstacle lines are offered only when their steps change by ``change_steps`` or
  more, so it speaks on change.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hallnav.edge.guide.steps import Steps
from hallnav.shared.messages import ANNOUNCE_KINDS

STOP, OBSTACLE, TURN, DISTANCE, PROGRESS = ANNOUNCE_KINDS
# How long a line may wait for its turn before it is no longer true (s).
STALE_S = {STOP: 2.0, OBSTACLE: 1.5, TURN: 3.0, DISTANCE: 2.0, PROGRESS: 10.0}
FRONT = {"ahead": "in the front", "left": "on the left", "right": "on the right"}
TURN_WORDS = {"left": "turning left", "right": "turning right", "back": "turning around"}


@dataclass(frozen=True)
class Line:
    """One thing to say."""

    kind: str
    text: str
    steps: int | None = None
    slot: str = ""   # a newer line of the same slot replaces a waiting one; "" : the kind

    @property
    def priority(self) -> int:
        return ANNOUNCE_KINDS.index(self.kind)


def steps_word(n: int) -> str:
    return f"{n} step" if n == 1 else f"{n} steps"


# -- paper B's phrases and the route's -------------------------------------------------------

def distance_line(side: str, n: int) -> Line:
    where = "ahead" if side == "ahead" else f"on the {side}"
    return Line(DISTANCE, f"the safe distance {where} is {steps_word(n)}", n, f"distance-{side}")


def obstacle_line(name: str, side: str, n: int) -> Line:
    what = "obstacle" if name in ("", "obstacle") else name
    return Line(OBSTACLE, f"the {what} {FRONT[side]} is {steps_word(n)} away", n)


def turn_line(turn: str, n: int | None) -> Line:
    words = TURN_WORDS.get(turn, "going straight on")
    return Line(TURN, f"{words} now" if not n else f"{words} in {steps_word(n)}", n)


def stop_line(reason: str) -> Line:
    return Line(STOP, f"stop, {reason}" if reason else "stop")


def progress_line(text: str, n: int | None = None) -> Line:
    return Line(PROGRESS, text, n)


# -- the announcer -----------------------------------------------------------------------------

class Announcer:
    """Chooses the next line to say; see the module docstring."""

    def __init__(self, min_interval_s: float = 1.5, repeat_s: float = 8.0, change_steps: int = 2,
                 obstacle_steps: int = 8) -> None:
        self.min_interval_s = min_interval_s
        self.repeat_s = repeat_s
        self.change_steps = change_steps
        self.obstacle_steps = obstacle_steps
        self._waiting: dict[str, tuple[Line, float]] = {}
        self._said: dict[str, float] = {}          # text -> when it was last said
        self._last_at = -math.inf
        self._floor: dict[str, int] = {}          # side -> steps last offered
        self._obstacle: tuple[str, str, int] | None = None

    def offer(self, line: Line, now: float) -> None:
        """Something that could be said now; the newest of a kind replaces the older."""
        said = self._said.get(line.text)
        if said is not None and now - said < self.repeat_s:
            return
        self._waiting[line.slot or line.kind] = (line, now)

    def offer_steps(self, steps: Steps, now: float) -> None:
        """Paper B's floor and obstacle phrases, when they changed enough to be worth saying."""
        if steps.obstacle is not None and steps.obstacle_steps is not None \
                and steps.obstacle_steps <= self.obstacle_steps and steps.obstacle_side is not None:
            key = (steps.obstacle, steps.obstacle_side, steps.obstacle_steps)
            old = self._obstacle
            if old is None or old[:2] != key[:2] or abs(old[2] - key[2]) >= self.change_steps:
                self._obstacle = key
                self.offer(obstacle_line(*key), now)
        elif steps.obstacle is None:
            self._obstacle = None
        for side in ("ahead", "right", "left"):
            n = steps.side(side)
            old_n = self._floor.get(side)
            if old_n is None or abs(n - old_n) >= max(self.change_steps, round(0.25 * old_n)):
                self._floor[side] = n
                if side == "ahead" or n <= self.obstacle_steps // 2:   # a near wall beside is news, a far one not
                    self.offer(distance_line(side, n), now)

    def next(self, now: float) -> Line | None:
        """The line to say now, or None: the most urgent that waits, when the interval allows."""
        for slot, (line, at) in list(self._waiting.items()):
            if now - at > STALE_S[line.kind]:
                del self._waiting[slot]
        if not self._waiting:
            return None
        slot, (line, _) = min(self._waiting.items(), key=lambda item: item[1][0].priority)
        if line.kind != STOP and now - self._last_at < self.min_interval_s:
            return None
        del self._waiting[slot]
        self._last_at = now
        self._said[line.text] = now
        if len(self._said) > 256:   # forget lines said long ago
            self._said = {t: at for t, at in self._said.items() if now - at < self.repeat_s}
        return line

    def reset_floor(self) -> None:
        """Say the floor again on the next offer (after a turn: a new hallway's numbers are news)."""
        self._floor.clear()
        self._obstacle = None

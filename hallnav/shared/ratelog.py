"""Logging that a flood cannot turn into a flood of log lines.

A service that counts bad payloads logs the first few of each kind, then
one line per ``every`` (with the running count), so 100,000 hostile
payloads cost a few dozen lines of journal, not megabytes::

    bad = Throttled(log, first=20, every=1000)
    bad.warning(("r1", "event"), "bad event from %s: %s", robot, problem)
"""

from __future__ import annotations

import collections
import logging
from collections.abc import Hashable

MAX_TAGS = 1024   # distinct tags remembered; hostile names beyond that share one


class Throttled:
    def __init__(self, log: logging.Logger, first: int = 20, every: int = 1000):
        self.log, self.first, self.every = log, first, every
        self.counts: collections.Counter = collections.Counter()

    def warning(self, tag: Hashable, message: str, *args: object) -> bool:
        """Log ``message`` if this is one of the first ``first`` of ``tag``, or every ``every``-th; say if it did."""
        if tag not in self.counts and len(self.counts) >= MAX_TAGS:
            tag = "(other)"
        self.counts[tag] += 1
        n = self.counts[tag]
        if n <= self.first or n % self.every == 0:
            self.log.warning(message + " (%d so far)", *args, n)
            return True
        return False

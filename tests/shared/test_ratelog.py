"""Throttled logging: a flood of bad payloads costs a bounded number of log lines (shared/ratelog.py)."""

from __future__ import annotations

import logging

from hallnav.shared.ratelog import MAX_TAGS, Throttled


def test_the_first_few_then_one_in_every_thousand(caplog):
    bad = Throttled(logging.getLogger("t"), first=20, every=1000)
    with caplog.at_level(logging.WARNING):
        logged = sum(bad.warning(("r1", "event"), "bad event: %s", "x") for _ in range(100_000))
    assert logged == 20 + 100 == len(caplog.records)
    assert caplog.records[-1].getMessage().endswith("(100000 so far)")


def test_hostile_tags_cannot_grow_it_without_bound():
    bad = Throttled(logging.getLogger("t"), first=1, every=10**9)
    for k in range(MAX_TAGS * 5):
        bad.warning(f"robot-{k}", "bad")
    assert len(bad.counts) == MAX_TAGS + 1 and bad.counts["(other)"] == MAX_TAGS * 4

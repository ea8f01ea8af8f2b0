"""The report of `hallnav bench chaos`: a check with its figures, the host line, and the event-log comparison.

``compare_events`` matches the events the operator saw against the offboard's
stored rows, by (boot, seq) where the edge numbers them, else by (t_ns, kind);
``_events_ok``/``_events_line`` judge and print the result.
"""

from __future__ import annotations

import os
import platform
import statistics
from collections import Counter
from dataclasses import dataclass
from pathlib import Path


@dataclass
class Check:
    name: str
    ok: bool
    figures: str

    def line(self) -> str:
        return f"{'PASS' if self.ok else 'FAIL'}  {self.name}: {self.figures}"


def host_line() -> str:
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (f"host: {platform.platform()} {platform.machine()}, {os.cpu_count()} cores ({model}), "
            f"load {load:.1f}, Python {platform.python_version()}")


def _stats(values: list[float]) -> str:
    if not values:
        return "n/a"
    return f"median {statistics.median(values):.1f} s, max {max(values):.1f} s"


def event_key(boot: int, seq: int, t_ns: int, kind: str, by_boot: bool) -> tuple:
    """How an event is named: (boot, seq) where the edge numbers its runs and events, else (t_ns, kind)."""
    return ("b", boot, seq) if by_boot and boot and seq else ("t", t_ns, kind)


def compare_events(published: list, stored: list[tuple], db_has_boot: bool) -> dict:
    """Published ``Event``\\ s against stored (boot, seq, t_ns, kind) rows: missing, duplicated, unexpected."""
    by_boot = db_has_boot and bool(published) and all(e.boot and e.seq for e in published)
    pub = Counter(event_key(e.boot, e.seq, e.t_ns, e.kind, by_boot) for e in published)
    rows = Counter(event_key(b or 0, s or 0, t, k, by_boot) for b, s, t, k in stored)
    missing = {k for k in pub if k not in rows}
    kinds = Counter(e.kind for e in published if event_key(e.boot, e.seq, e.t_ns, e.kind, by_boot) in missing)
    gaps = 0
    if by_boot:   # numbers 1..n of a run that nobody stored, seen here or not (the outage's events)
        for boot in {e.boot for e in published}:
            kept = {s for b, s, _t, _k in stored if b == boot and s}
            top = max([e.seq for e in published if e.boot == boot] + list(kept))
            gaps += sum(1 for n in range(1, top + 1) if n not in kept)
    return {"published": sum(pub.values()), "stored": sum(rows.values()), "missing": len(missing), "gaps": gaps,
            "duplicated": sum(n - 1 for n in rows.values() if n > 1),
            "unexpected": sum(1 for k in rows if k not in pub),
            "matched_by": "(boot, seq)" if by_boot else "(t_ns, kind)", "missing_kinds": dict(kinds),
            "published_twice": sum(n - 1 for n in pub.values() if n > 1)}


def _events_ok(events: dict) -> bool:
    return events["missing"] == 0 and events["duplicated"] == 0 and events["gaps"] == 0


def _events_line(events: dict) -> str:
    return (f"published {events['published']}, stored {events['stored']}, missing {events['missing']}"
            + (f" {events['missing_kinds']}" if events["missing"] else "")
            + f", duplicated {events['duplicated']}, matched by {events['matched_by']}"
            + (f"; gaps in the edge's numbering {events['gaps']}" if events["matched_by"] == "(boot, seq)" else ""))

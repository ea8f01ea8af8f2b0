"""docs/telemetry.md lists exactly the fields of the telemetry schemas."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

from hallnav.offboard import telemetry

DOC = Path(__file__).resolve().parents[2] / "docs" / "telemetry.md"


def documented_tables() -> list[set[str]]:
    tables, current = [], None
    for line in DOC.read_text().splitlines():
        m = re.match(r"\| `(\w+)` \|", line)
        if m:
            if current is None:
                current = set()
                tables.append(current)
            current.add(m.group(1))
        elif not line.startswith("|"):
            current = None
    return tables


def test_doc_tables_match_the_schemas():
    classes = [telemetry.PoseTelemetry, telemetry.MissionTelemetry, telemetry.SafetyTelemetry,
               telemetry.HealthTelemetry, telemetry.FleetTelemetry, telemetry.FleetEntry]
    expected = [{f.name for f in dataclasses.fields(c)} - {"robot", "v"} for c in classes[:5]]
    expected.append({f.name for f in dataclasses.fields(telemetry.FleetEntry)})
    expected.append({f.name for f in dataclasses.fields(telemetry.BlockedHallway)})
    assert documented_tables() == expected

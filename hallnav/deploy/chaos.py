"""`hallnav bench chaos`: kill the services mid-mission and check that the system recovers.

Usage:
    hallnav bench chaos                                  # all three scenarios, 20 offboard kills
    hallnav bench chaos --scenario offboard --kills 2
    hallnav bench chaos --scenario router --outage 5 --json chaos.json
    hallnav bench chaos --scenario camera --stalls 5
    hallnav bench chaos --scenario offboard --kills 1 --kill-on turn_start   # a restart mid-turn
    hallnav bench chaos --logs chaos-logs/               # keep the configs, service logs and databases

Each process scenario runs the deployment as separate OS processes on
loopback: ``hallnav router`` with the shipped logins and access control
(deploy/zenoh/router.json5) on a free port, ``hallnav offboard`` (the shipped
offboard.yaml, its database in the work folder) and one edge ``r1`` on the
simulator with ground-truth perception (sim_oracle), an empty building and
the sim at wall-clock pace (``--pace lockstep`` runs it as fast as the CPU
goes). This process watches as the operator login: the mission telemetry,
the edge's status and events, and both liveliness tokens.

- offboard: missions one after another between the map's places; during
  them the offboard is killed with SIGKILL ``--kills`` times at random
  moments and started again as systemd would (same command, same database,
  ``--restart-sec`` later). Checks: every mission resumes and arrives; every
  event the edge published is in the offboard's SQLite log once (matched by
  (boot, seq) where the edge numbers its events, else by (t_ns, kind)), and
  no number of the edge's sequence is missing there; no mission drives
  clearly further than planned (more than 1.1 x + 3 m: a detour).
- router: a mission underway, the router killed with SIGKILL and started
  again on the same port ``--outage`` seconds later. Checks: the edge holds
  the robot while the offboard is out of reach (its link policy: odometry
  over the outage, its status and its link_lost event), and the mission
  arrives once the router is back; the events of the outage reach the log.
- camera: the camera stops delivering frames mid-route. The edge process
  has no fault hook for its camera, so this runs in this process: the real
  EdgeLoop with the sim camera and sim body at wall-clock pace. Check: the
  stop (zero target velocity) comes by the stale rule's ``stale_frames``-th
  missing frame; its time after the last frame, in frame periods, is
  printed (3 to 4: the rule waits 3 periods, the loop notices on its next
  iteration), and the robot drives on once frames come back.

It prints every check with PASS/FAIL and its figures, and the machine it ran
on; ``--json FILE`` writes them all. Exit status 0 only when every check
passes; every process it started is stopped at the end, also on Ctrl-C.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

from hallnav.deploy.chaos_checks import Check, host_line
from hallnav.deploy.chaos_rig import ChaosError, Rig
from hallnav.deploy.chaos_scenarios import scenario_camera, scenario_offboard, scenario_router
from hallnav.shared.errors import CommandError

# This module is the command; the processes are in chaos_rig, the scenarios in chaos_scenarios,
# the checks and the event-log comparison in chaos_checks.
SCENARIOS = ("offboard", "router", "camera")


# --- the command ---------------------------------------------------------------------------------


def _broken(name: str, exc: Exception, say) -> tuple[list[Check], dict]:
    text = str(exc) if isinstance(exc, (ChaosError, RuntimeError)) else f"{type(exc).__name__}: {exc}"
    say(f"{name}: {text}")
    return [Check(f"{name}: scenario ran to its end", False, text.splitlines()[0] if text else "?")], \
        {"error": text}


def _run_process_scenario(name: str, fn, args: argparse.Namespace, base: Path, say) -> tuple[list[Check], dict]:
    work = base / name
    work.mkdir(parents=True, exist_ok=True)
    try:
        rig = Rig(work, args)
    except Exception as exc:
        return _broken(name, exc, say)
    with rig.procs:
        try:
            checks, data = fn(rig, args, say)
        except Exception as exc:   # a chaos run reports what broke, with the logs, rather than crash
            checks, data = _broken(name, exc, say)
        finally:
            codes = rig.down()
    data["exit_codes"] = codes
    data["logs"] = str(work / "logs")
    left = [c.name for c in rig.procs.children if c.alive()]
    if left:
        checks.append(Check(f"{name}: everything stopped", False, f"still running: {', '.join(left)}"))
    return checks, data


def run(args: argparse.Namespace) -> int:
    from hallnav.shared.mapfile import MapError, load_map

    if args.kills < 0:
        raise CommandError(f"--kills must be >= 0, got {args.kills}", 2)
    if args.kills_per_mission < 1:
        raise CommandError(f"--kills-per-mission must be >= 1, got {args.kills_per_mission}", 2)
    if args.stalls < 1:
        raise CommandError(f"--stalls must be >= 1, got {args.stalls}", 2)
    if not 0 < args.kill_after[0] <= args.kill_after[1]:
        raise CommandError(f"--kill-after: expected 0 < MIN <= MAX seconds, got {args.kill_after}", 2)
    try:
        load_map(args.map)
    except MapError as exc:
        raise CommandError(str(exc), 2) from None
    scenarios = SCENARIOS if args.scenario == "all" else (args.scenario,)
    base = Path(args.logs).resolve() if args.logs else Path(tempfile.mkdtemp(prefix="hallnav-chaos-"))
    base.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()

    def say(text: str) -> None:
        print(f"[{time.monotonic() - t0:6.1f} s] {text}", flush=True)

    host = host_line()
    say(f"hallnav bench chaos: {', '.join(scenarios)}; sim {args.pace}; work folder {base}")
    checks: list[Check] = []
    results: dict[str, Any] = {}
    for name in scenarios:
        t_scenario = time.monotonic()
        say(f"--- {name}")
        if name == "camera":
            try:
                c, data = scenario_camera(args, say)
            except Exception as exc:
                c, data = _broken(name, exc, say)
        else:
            c, data = _run_process_scenario(name, scenario_offboard if name == "offboard" else scenario_router,
                                            args, base, say)
        data["wall_s"] = round(time.monotonic() - t_scenario, 1)
        checks += c
        results[name] = data
    ok = all(c.ok for c in checks)
    print()
    print(host)
    for check in checks:
        print(check.line())
    print(f"{'PASS' if ok else 'FAIL'}: {sum(c.ok for c in checks)}/{len(checks)} checks in "
          f"{time.monotonic() - t0:.0f} s")
    if args.json:
        from hallnav.shared.atomic import write_text

        write_text(args.json, json.dumps({"ok": ok, "host": host, "args": {k: v for k, v in vars(args).items()
                                                                           if k != "func"},
                                          "checks": [asdict(c) for c in checks], "scenarios": results},
                                         indent=2, default=str))
    if not args.logs and ok:
        shutil.rmtree(base, ignore_errors=True)
    elif not ok:
        print(f"logs and databases kept in {base}")
    return 0 if ok else 1


def add_arguments(p: argparse.ArgumentParser) -> None:
    from hallnav.shared.mapfile import default_map_path
    from hallnav.shared.messages import EVENT_KINDS as EVENT_CHOICES

    p.add_argument("--scenario", choices=(*SCENARIOS, "all"), default="all", help="what to break (default all)")
    p.add_argument("--kills", type=int, default=20, help="offboard SIGKILLs during missions (default 20)")
    p.add_argument("--kills-per-mission", type=int, default=3, metavar="N",
                   help="each mission gets 1..N of the kills, drawn at random (default 3)")
    p.add_argument("--restart-sec", type=float, default=1.0, metavar="S",
                   help="offboard restarted this long after its death, as systemd's RestartSec (default 1)")
    p.add_argument("--kill-after", type=float, nargs=2, default=(3.0, 12.0), metavar=("MIN", "MAX"),
                   help="each kill comes a random MIN..MAX seconds into a mission's driving (default 3 12)")
    p.add_argument("--kill-on", metavar="EVENT", choices=EVENT_CHOICES,
                   help="kill the offboard right after the edge publishes this event (e.g. intersection, "
                        "turn_start) instead of at a random moment")
    p.add_argument("--outage", type=float, default=5.0, metavar="S",
                   help="router scenario: seconds the router stays down (default 5)")
    p.add_argument("--stalls", type=int, default=5, help="camera scenario: camera stalls mid-route (default 5)")
    p.add_argument("--pace", choices=("realtime", "lockstep"), default="realtime",
                   help="edge sim at wall-clock pace (default) or stepped as fast as the CPU goes")
    p.add_argument("--max-route", type=float, default=40.0, metavar="M",
                   help="prefer destinations at most this many metres away (default 40: 30-60 s at cruise)")
    p.add_argument("--mission-timeout", type=float, default=300.0, metavar="S",
                   help="a mission that has not ended this long after it was sent fails (default 300)")
    p.add_argument("--timeout", type=float, default=3600.0, metavar="S",
                   help="offboard scenario: stop sending missions after this many seconds (default 3600)")
    p.add_argument("--map", default=str(default_map_path()), help="map file (default: the shipped default map)")
    p.add_argument("--seed", type=int, default=0, help="kill moments, destinations, sim seed (default 0)")
    p.add_argument("--logs", metavar="DIR", help="keep configs, service logs and databases here "
                                                 "(default: a temp folder, removed when every check passes)")
    p.add_argument("--json", metavar="FILE", help="write the checks and every figure as JSON")


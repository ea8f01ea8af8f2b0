"""``hallnav bench fuzz``: hostile payloads against the deployment, every part its own process.

    hallnav bench fuzz                                          # 100,000 payloads (the CI size)
    hallnav bench fuzz --payloads 1000000 --json fuzz-1m.json   # the full run
    hallnav bench fuzz --payloads 5000 --seed 3 --logs /tmp/fuzz  # keep the services' logs

It starts ``hallnav router`` (the shipped router.json5: logins and access
control) on a free loopback port, ``hallnav offboard`` (the shipped
offboard.yaml) and one ``hallnav edge`` for robot r1 on the simulator with
ground-truth perception, each a separate process (``procs.ProcessGroup``).
Once the offboard sees r1 it opens three sessions with the shipped logins --
``edge`` (may put on ``hallnav/*/edge/{prediction,status,event}``),
``operator`` (may query ``edge/cmd``, ``mission/request``, telemetry and the
map, and put on ``edge/cmd``) and ``offboard`` (the one role that may ask an
edge for its recent events, ``edge/events``) -- and sends N payloads over
every key a service subscribes to and every queryable it serves.

Payloads (``fuzz_payloads.Fuzzer``, pure and deterministic per seed): random bytes; valid
messages mutated (truncated, bit-flipped, a field removed, added or retyped, a
wrong ``v`` including true and 1.0, NaN and infinities, hostile robot names);
deep nesting; sizes up to 1 MB; wrong top-level types; JSON oddities; keys
naming hostile robots (``r1\\n``, unicode, 64+ characters, ``fleet``, ``*``) and
robots never seen (fake0..fake999). Each payload is classified with the real
decoders: one that decodes and names the robot of its key is *valid*, and only
these are ever sent valid: messages of fake robots (they test the service's
robot limit) and ``status`` requests. No valid command for r1 is ever sent.

Puts are reliable with congestion control BLOCK, so that every payload that
passes the router reaches the services and the counts can be compared exactly.
Gets run at most ``--in-flight`` at a time; each must be answered (ok or err)
within ``--get-timeout``. At the end it compares what the services counted
(offboard health ``decode_errors_by_key``, fleet ``decode_errors`` and
``robots_refused``, the edge's ``bad_commands``) with what was sent invalid to
each key, checks that telemetry still flows and that a real ``goto`` still
arrives.

Memory: VmRSS of each process after the warm-up (the first 10 % of the
payloads, and at least the sweep that opens each stream) and at the end. The
sweep spends, once, what a service keeps once spent: a burst of payloads up to
1 MB to every receiver and every fake robot's keys, with valid messages that
fill the offboard's robot table (max_robots). What grows after it is growth
under sustained hostile input: the two streams are paced to the same share
(``Sender``), so the mix of traffic after the warm-up is the mix in it, and the
offboard forgets a silent fake robot after 20 s (``FORGET_AFTER_S``; deployed:
600 s), so its robot table churns from the start. The services run with ``MALLOC_ARENA_MAX=1``
(``--malloc-arena-max``; 0: glibc's default, as deployed): with one arena per
thread, a 1 MB payload that lands on a zenoh thread whose arena never held one
raises that process's RSS by a step of 10-20 MB that it keeps but does not
repeat (measured: flat after ~70,000 payloads), which would read as growth.
``rss_series`` in the JSON has the samples every 5 s.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
import threading
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hallnav.deploy.fuzz_deployment import Deployment, Latest, Sender, Tally, decode_edge_status, machine_line
from hallnav.deploy.fuzz_payloads import DESTINATION, GET_KINDS, PUT_KINDS, PUT_SHARE, ROBOT, SWEEP
from hallnav.deploy.procs import ProcessGroup
from hallnav.shared import keys, paths


@dataclass
class Check:
    name: str
    ok: bool
    detail: str


def _counters(dep: Deployment, fleet: Latest, edge: Latest, timeout: float = 8.0) -> dict:
    """What the services have counted, now: per robot (offboard health), fleet, the edge's own status."""
    since = time.monotonic()
    health = {}
    for key, value in dep.telemetry(f"{keys.ROOT}/*/telemetry/health", timeout=timeout).items():
        try:
            health[keys.robot_of(key)] = value
        except ValueError:
            continue
    fleet_value = fleet.wait_newer(since, timeout) or fleet.value or {}
    status = edge.wait_newer(since, timeout) or edge.value
    r1 = health.get(ROBOT, {})
    by_key = dict(r1.get("decode_errors_by_key", {}))
    others = {r: h for r, h in health.items() if r != ROBOT}
    return {
        "r1": {k: by_key.get(k, 0) for k in ("prediction", "status", "event", "request", "cmd")},
        "edge_bad_commands": status.bad_commands if status is not None else None,
        "fleet_decode_errors": fleet_value.get("decode_errors", 0),
        "robots_refused": fleet_value.get("robots_refused", 0),
        "other_decode_errors": sum(v for h in others.values()
                                   for k, v in h.get("decode_errors_by_key", {}).items() if k != "cmd"),
        "other_handled": sum(h.get("predictions", 0) + h.get("events", 0) for h in others.values()),
        "robots_known": len(health),
        "fleet_robots": len(fleet_value.get("robots", [])),
    }


def _delta(now: dict, base: dict) -> dict:
    out = {}
    for key, value in now.items():
        if isinstance(value, dict):
            out[key] = _delta(value, base.get(key, {}))
        elif isinstance(value, int) and key not in ("robots_known", "fleet_robots"):
            out[key] = value - (base.get(key) or 0)
        else:
            out[key] = value
    return out


def _expected(tally: Tally) -> dict:
    """What the services must have counted, from what was sent and how the decoders judge it."""
    t = tally.total
    return {
        "r1": {k: t(kind=k, verdict="invalid", robot_class="r1") for k in ("prediction", "status", "event", "request")},
        # The edge counts the command queries that do not decode and every command put (all are refused).
        "edge_bad_commands": t(kind="cmd", verdict="invalid") - t(kind="cmd", verdict="invalid", why="robot")
        + t(kind="cmd_put") + t(kind="events", verdict="invalid"),
        "edge_robot_mismatch_queries": t(kind="cmd", verdict="invalid", why="robot"),
        "other_invalid": sum(t(kind=k, verdict="invalid", robot_class=c)
                             for k in ("prediction", "status", "event", "request") for c in ("other", "hostile")),
        "other_valid": sum(t(kind=k, verdict="valid", robot_class="other") for k in ("prediction", "status", "event")),
        "other_valid_status": t(kind="status", verdict="valid", robot_class="other"),
        "acl": t(kind="acl"),
    }


def _settle(dep: Deployment, fleet: Latest, edge: Latest, base: dict, expected: dict, limit_s: float) -> dict:
    """Read the counters until they match what was sent or stop moving (the services may lag)."""
    deadline = time.monotonic() + limit_s
    last, still = None, 0
    while True:
        now = _delta(_counters(dep, fleet, edge), base)
        matched = (now["r1"]["prediction"] == expected["r1"]["prediction"]
                   and now["r1"]["status"] == expected["r1"]["status"]
                   and now["r1"]["event"] == expected["r1"]["event"]
                   and now["r1"]["request"] == expected["r1"]["request"]
                   and now["edge_bad_commands"] == expected["edge_bad_commands"]
                   + expected["edge_robot_mismatch_queries"]
                   and now["r1"]["cmd"] == now["edge_bad_commands"]   # the offboard's relay has caught up
                   and now["fleet_decode_errors"] + now["other_decode_errors"] == expected["other_invalid"])
        still = still + 1 if now == last else 0
        if matched or still >= 3 or time.monotonic() > deadline:
            return now
        last = now
        time.sleep(1.0)


def _scan_logs(procs: ProcessGroup) -> dict[str, int]:
    found = {}
    for child in procs.children:
        try:
            text = child.log_path.read_text(errors="replace")
        except OSError:
            continue
        found[child.name] = text.count("Traceback (most recent call last)") + text.count("internal error")
    return found


def _groups_left(pids: list[int]) -> list[int]:
    """Process groups (the children's, one each) that still hold a process."""
    left = []
    for pid in pids:
        try:
            os.killpg(pid, 0)
        except ProcessLookupError:
            continue
        except PermissionError:
            pass
        left.append(pid)
    return left


def run(args) -> int:
    """``hallnav bench fuzz``: start, fuzz, measure, stop; 0 if every check passes."""
    started = time.monotonic()
    keep = args.logs is not None
    folder = Path(args.logs) if keep else Path(tempfile.mkdtemp(prefix="hallnav-fuzz-"))
    folder.mkdir(parents=True, exist_ok=True)
    n_put = round(args.payloads * PUT_SHARE)
    n_get = args.payloads - n_put
    tally = Tally()
    checks: list[Check] = []
    figures: dict[str, Any] = {"payloads_requested": args.payloads, "seed": args.seed, "logs": str(folder / "logs")}
    print(f"hallnav bench fuzz: {args.payloads} payloads ({n_put} puts, {n_get} gets, at most {args.in_flight} "
          f"in flight), seed {args.seed}; services with "
          + (f"MALLOC_ARENA_MAX={args.malloc_arena_max}" if args.malloc_arena_max > 0 else "glibc's default arenas"))
    print(machine_line())
    sys.stdout.flush()
    pids: list[int] = []
    exit_codes: dict[str, int] = {}
    with ProcessGroup(folder / "logs") as procs:
        dep = Deployment(procs, folder)
        subs: list[Latest] = []
        try:
            try:
                dep.start(timeout=args.start_timeout, malloc_arena_max=args.malloc_arena_max)
                pids = [c.popen.pid for c in procs.children]
                dep.open_sessions()
                dep.wait_robot_seen(timeout=args.start_timeout)
            except RuntimeError as exc:
                print(f"hallnav bench fuzz: the deployment did not start: {exc}", file=sys.stderr)
                return 2
            figures["startup_s"] = round(time.monotonic() - started, 1)
            operator = dep.sessions["operator"]
            fleet = Latest(operator, keys.FLEET_TELEMETRY, json.loads)
            edge_status = Latest(operator, keys.status(ROBOT), decode_edge_status)
            subs += [fleet, edge_status]
            base = _counters(dep, fleet, edge_status)
            edge_status.close()   # the fuzz puts on this key too: decode none of it while sending
            figures["baseline"] = base

            crashes = _fuzz(args, dep, tally, n_put, n_get, figures, fleet)

            edge_status = Latest(operator, keys.status(ROBOT), decode_edge_status)
            subs.append(edge_status)
            expected = _expected(tally)
            counted = _settle(dep, fleet, edge_status, base, expected, limit_s=60.0)
            figures["expected"], figures["counted"] = expected, counted
            figures["rss_end_kb"] = dep.rss_kb()
            crashes += [c.name for c in procs.children if not c.alive() and c.name not in crashes]
            for name in crashes:
                figures.setdefault("crash_logs", {})[name] = dep.child(name).log_tail(40)
            checks += _judge_run(args, tally, figures, expected, counted, crashes)
            if not crashes:
                checks += _after(dep, fleet, figures)
            figures["log_problems"] = _scan_logs(procs)
            bad_logs = {k: v for k, v in figures["log_problems"].items() if v}
            checks.append(Check("no tracebacks or internal errors in the services' logs", not bad_logs,
                                ", ".join(f"{k}: {v}" for k, v in bad_logs.items()) or "none"))
        finally:
            for sub in subs:
                sub.close()
            dep.close_sessions()
            exit_codes = procs.stop_all()
    figures["exit_codes"] = exit_codes
    left = _groups_left(pids)
    checks.append(Check("every process stopped (SIGTERM) and nothing left running",
                        not left and all(code in (0, -15) for code in exit_codes.values()),
                        f"exit codes {exit_codes}; process groups left: {left or 'none'}"))
    figures["seconds_total"] = round(time.monotonic() - started, 1)
    return _report(args, tally, figures, checks, folder, keep)


def _fuzz(args, dep: Deployment, tally: Tally, n_put: int, n_get: int, figures: dict, fleet: Latest) -> list[str]:
    """Send every case (two threads), watch the children and take the warm-up memory sample; the crashed."""
    stop = threading.Event()
    figures["robots_peak"] = 0
    figures["rss_start_kb"] = dep.rss_kb()
    t0 = time.monotonic()
    sender = Sender(dep, tally, args.seed, n_put, n_get, args.in_flight, args.get_timeout,
                    t0 + args.max_seconds, stop)
    threads = [threading.Thread(target=sender.run_puts, name="fuzz-puts", daemon=True),
               threading.Thread(target=sender.run_gets, name="fuzz-gets", daemon=True)]
    for thread in threads:
        thread.start()
    warm_at = max(1, args.payloads // 10)
    crashes: list[str] = []
    next_note = t0 + 15.0
    next_rss = t0
    series = figures["rss_series"] = []    # [seconds, payloads sent, {process: kB}]: growth or a plateau?
    try:
        while any(thread.is_alive() for thread in threads):
            time.sleep(0.25)
            sender.collect()
            if time.monotonic() >= next_rss:
                next_rss += 5.0
                series.append([round(time.monotonic() - t0, 1), sender.progress(), dep.rss_kb(),
                               _offboard_lag(dep, tally)])
            fleet_now = fleet.value or {}
            figures["robots_peak"] = max(figures["robots_peak"], len(fleet_now.get("robots", [])))
            swept = sender.sent["put"] >= min(n_put, SWEEP["put"]) and sender.sent["get"] >= min(n_get, SWEEP["get"])
            if "rss_warm_kb" not in figures and sender.progress() >= warm_at and swept:
                figures["rss_warm_kb"] = dep.rss_kb()
                figures["warm_at_s"] = round(time.monotonic() - t0, 1)
            crashes = [c.name for c in dep.procs.children if not c.alive()]
            if crashes:
                figures["last_cases_before_crash"] = {s: [c.describe() for c in sender.recent[s]]
                                                      for s in ("put", "get")}
                stop.set()
                break
            if time.monotonic() >= next_note:
                next_note += 15.0
                done = sender.progress()
                print(f"  ... {done}/{args.payloads} sent in {time.monotonic() - t0:.0f} s "
                      f"({done / (time.monotonic() - t0):.0f}/s)", file=sys.stderr, flush=True)
    except KeyboardInterrupt:
        stop.set()
        raise
    for thread in threads:
        thread.join(timeout=30.0)
    figures["send_s"] = round(time.monotonic() - t0, 1)
    figures["sent"] = dict(sender.sent)
    figures["gets_hung"] = not sender.drain(args.get_timeout + 15.0)
    figures["drain_s"] = round(time.monotonic() - t0 - figures["send_s"], 1)
    if "rss_warm_kb" not in figures:
        figures["rss_warm_kb"] = dep.rss_kb()
    return crashes


def _offboard_lag(dep: Deployment, tally: Tally) -> int | None:
    """Bad r1 robot-link payloads sent but not yet counted by the offboard: its backlog, roughly."""
    sent = sum(tally.total(kind=k, verdict="invalid", robot_class="r1") for k in ("prediction", "status", "event"))
    try:
        health = dep.telemetry(keys.telemetry(ROBOT, "health"), timeout=2.0).get(keys.telemetry(ROBOT, "health"))
    except Exception:  # a slow answer is no figure
        return None
    if not health:
        return None
    by_key = health.get("decode_errors_by_key", {})
    return sent - sum(by_key.get(k, 0) for k in ("prediction", "status", "event"))


def _judge_run(args, tally: Tally, figures: dict, expected: dict, counted: dict, crashes: list[str]) -> list[Check]:
    from hallnav.offboard.config import load as load_offboard

    checks = []
    sent = sum(figures["sent"].values())
    errors = sum(tally.send_errors.values())
    checks.append(Check(f"all {args.payloads} payloads sent within --max-seconds {args.max_seconds:g}",
                        sent == args.payloads,
                        f"{sent} sent in {figures['send_s']} s ({sent / max(figures['send_s'], 1e-9):.0f}/s), "
                        f"{errors} refused by the local session"))
    checks.append(Check("no crash: router, offboard and edge still running", not crashes,
                        "exited: " + ", ".join(crashes) if crashes else "all three alive"))
    raising = {(k, w): n for (k, v, w, _r), n in tally.sent.items() if w.startswith("raises")}
    checks.append(Check("the decoders reject every bad payload with DecodeError (nothing else escapes)",
                        not raising, ", ".join(f"{n} {k} payloads {w}" for (k, w), n in sorted(raising.items()))
                        + (f"; e.g. on {tally.raising[0]['key']}: {tally.raising[0]['head_hex'][:80]}..."
                           if tally.raising else "") if raising else "none raised"))
    gets = figures["sent"].get("get", 0)
    checks.append(Check("every get answered (ok or err) within its timeout",
                        not tally.unanswered and not figures["gets_hung"],
                        f"{gets} gets, {tally.replies} replies, {len(tally.unanswered)} unanswered"
                        + (", some never finished" if figures["gets_hung"] else "")))
    checks.append(Check("no invalid request or command answered ok; every reply decodes",
                        not tally.ok_invalid and not tally.bad_replies,
                        f"{len(tally.ok_invalid)} invalid answered ok, {len(tally.bad_replies)} undecodable replies"))
    for key in ("prediction", "status", "event", "request"):
        want, got = expected["r1"][key], counted["r1"][key]
        checks.append(Check(f"offboard counted every bad r1 {key}", want == got,
                            f"sent invalid {want}, counted {got} (decode_errors_by_key.{key})"))
    want, got = expected["edge_bad_commands"], counted["edge_bad_commands"]
    relayed = counted["r1"]["cmd"]
    mismatch = expected["edge_robot_mismatch_queries"]
    checks.append(Check("edge counted every bad command (bad_commands), the offboard relays it",
                        got is not None and got == want + mismatch and relayed == got,
                        f"sent {want} undecodable queries and refused puts + {mismatch} queries naming another "
                        f"robot; edge counted {got}, offboard health cmd {relayed}"
                        + (f" ({want + mismatch - got} rejections not counted)" if got is not None and
                           got != want + mismatch else "")))
    want = expected["other_invalid"]
    got = counted["fleet_decode_errors"] + counted["other_decode_errors"]
    checks.append(Check("bad payloads on other and hostile robots' keys all counted", want == got,
                        f"sent invalid {want}, counted {got} (fleet decode_errors {counted['fleet_decode_errors']} "
                        f"+ other robots' {counted['other_decode_errors']}); {expected['acl']} puts from roles the "
                        f"ACL refuses sent, none may count"))
    max_robots = load_offboard(paths.shipped("deploy/config/offboard.yaml")).max_robots
    # Robots the offboard forgot (silent for FORGET_AFTER_S) take their handled counts with them, so the
    # handled share is a lower bound; the peak, sampled every 5 s, must reach the limit and never pass it.
    peak = max(figures.get("robots_peak", 0), counted["robots_known"])
    handled = counted["other_handled"] + counted["robots_refused"]
    checks.append(Check(f"robot limit holds (at most {max_robots} robots, reached) and fake robots beyond it are "
                        f"refused", peak == max_robots and counted["robots_refused"] > 0
                        and handled <= expected["other_valid"],
                        f"peak {peak} robots (sampled every 5 s), {counted['robots_known']} at the end, "
                        f"robots_refused {counted['robots_refused']}; {expected['other_valid']} valid fake-robot "
                        f"messages sent, {handled} handled by robots still known or refused"))
    start, warm, end = figures["rss_start_kb"], figures["rss_warm_kb"], figures["rss_end_kb"]
    growth = {name: (end.get(name) or 0) - (warm.get(name) or 0) for name in warm}
    figures["rss_growth_kb"] = growth
    checks.append(Check(f"memory: RSS growth after the warm-up at most {args.max_growth_mb:g} MB each",
                        all(warm.get(n) and end.get(n) and g <= args.max_growth_mb * 1024 for n, g in growth.items()),
                        ", ".join(f"{n} {(warm.get(n) or 0) / 1024:.0f} -> {(end.get(n) or 0) / 1024:.0f} MB "
                                  f"({g / 1024:+.1f}; {(start.get(n) or 0) / 1024:.0f} MB before the fuzz)"
                                  for n, g in growth.items())))
    return checks


def _after(dep: Deployment, fleet: Latest, figures: dict) -> list[Check]:
    """Telemetry still flows, and a real goto still arrives."""
    from hallnav.offboard.telemetry import HealthTelemetry, MissionTelemetry

    operator = dep.sessions["operator"]
    checks = []
    health = Latest(operator, keys.telemetry(ROBOT, "health"), HealthTelemetry.from_json)
    since = time.monotonic()
    try:
        sample = health.wait_newer(since, 3.0)
    finally:
        health.close()
    age = time.time() - sample.t if sample is not None else None
    checks.append(Check("telemetry still flowing: a fresh r1 health sample within 3 s",
                        sample is not None and age is not None and age < 3.0,
                        f"after {health.at - since:.2f} s, t {age:.2f} s old" if sample is not None else "none came"))
    mission = Latest(operator, keys.telemetry(ROBOT, "mission"), MissionTelemetry.from_json)
    t0 = time.monotonic()
    try:
        reply = dep.request("goto", DESTINATION)
        arrived = None
        if reply is not None and reply.ok:
            deadline = t0 + 180.0
            while time.monotonic() < deadline and dep.procs.children and all(c.alive() for c in dep.procs.children):
                value = mission.value
                if value is not None and value.id == reply.mission and value.state == "arrived":
                    arrived = time.monotonic() - t0
                    break
                time.sleep(0.2)
    finally:
        mission.close()
    last = mission.value
    figures["goto_s"] = round(arrived, 1) if arrived is not None else None
    checks.append(Check(f"a valid 'goto {ROBOT} {DESTINATION}' as the operator arrives within 180 s",
                        arrived is not None,
                        f"arrived in {arrived:.1f} s" if arrived is not None else
                        f"reply {reply.code + ': ' + reply.reason if reply is not None else 'none'}; "
                        f"last mission state {last.state + ' ' + last.reason if last is not None else 'none'}"))
    return checks


def _report(args, tally: Tally, figures: dict, checks: list[Check], folder: Path, keep: bool) -> int:
    passed = all(c.ok for c in checks)
    kinds = Counter()
    invalid = Counter()
    for (kind, verdict, _why, _robot), n in tally.sent.items():
        kinds[kind] += n
        if verdict == "invalid":
            invalid[kind] += n
    figures.update(sent_by_kind=dict(kinds), invalid_by_kind=dict(invalid),
                   sent_by_verdict={f"{k} {v}{' ' + w if w else ''} {r}": n
                                    for (k, v, w, r), n in sorted(tally.sent.items())},
                   strategies=dict(tally.strategies), bytes_sent=tally.bytes_sent, biggest_payload=tally.biggest,
                   reply_codes=dict(tally.reply_codes), send_errors=dict(tally.send_errors),
                   unanswered=tally.unanswered[:20], ok_invalid=tally.ok_invalid[:20], raising=tally.raising,
                   bad_replies=tally.bad_replies[:20])
    sent = sum(kinds.values())
    print(f"sent {sent} payloads in {figures.get('send_s', 0)} s ({sent / max(figures.get('send_s', 0), 1e-9):.0f}/s), "
          f"{tally.bytes_sent / 1e6:.1f} MB, biggest {tally.biggest} bytes; startup {figures.get('startup_s')} s, "
          f"total {figures.get('seconds_total')} s")
    print("  by key kind (sent / invalid): " + ", ".join(f"{k} {kinds[k]}/{invalid[k]}"
                                                        for k in (*PUT_KINDS, *GET_KINDS) if kinds[k]))
    print("  strategies: " + ", ".join(f"{k} {n}" for k, n in tally.strategies.most_common()))
    counted, expected = figures.get("counted"), figures.get("expected")
    if counted and expected:
        print(f"  counted by the services: r1 {counted['r1']}, edge bad_commands {counted['edge_bad_commands']}, "
              f"fleet decode_errors {counted['fleet_decode_errors']}, other robots {counted['other_decode_errors']}, "
              f"robots_refused {counted['robots_refused']}, robots known {counted['robots_known']}")
    for check in checks:
        print(f"{'PASS' if check.ok else 'FAIL'}  {check.name}: {check.detail}")
    for what in ("unanswered", "ok_invalid", "bad_replies"):
        for item in figures[what][:5]:
            print(f"  {what}: {json.dumps(item)[:600]}")
    for name, tail in figures.get("crash_logs", {}).items():
        print(f"  {name} log ends:\n{tail}")
    if args.json:
        out = {"passed": passed, "machine": machine_line(), "checks": [c.__dict__ for c in checks],
               "figures": figures}
        tmp = Path(args.json).with_name(Path(args.json).name + ".tmp")
        tmp.write_text(json.dumps(out, indent=1, default=str))
        tmp.replace(args.json)
    if passed and not keep:
        shutil.rmtree(folder, ignore_errors=True)
    elif not passed:
        print(f"logs and the offboard's database kept in {folder}", file=sys.stderr)
    print("all checks passed" if passed else "FAILED: " + "; ".join(c.name for c in checks if not c.ok))
    return 0 if passed else 1

"""Operator commands: talk to the mission service and, for estop, to the robot directly.

Usage::

    hallnav goto r1 library              # plan and dispatch; exit 0 once the edge accepted
    hallnav pause r1 && hallnav resume r1
    hallnav estop r1                     # straight to the edge too: works with the offboard down
    hallnav status r1                    # latest telemetry from the mission service
    hallnav watch --count 10             # 10 telemetry samples as JSON lines
    hallnav close-hallway 25             # closes 25 and 26; routes around it are replanned

Exit status (scripts can tell the reasons apart):

    ====  =====================================================================
    code  meaning
    ====  =====================================================================
    0     accepted (by the mission service and, where it dispatches, the edge)
    1     another error (e.g. a bad --zenoh-config file)
    2     usage or bad request (a bad argument, rejected by the service)
    3     unknown destination (not a hallway ID or place of the map)
    4     robot offline (no liveliness token from its edge)
    5     no route (destination unreachable, e.g. hallways closed)
    6     timed out (the service or the edge did not answer within --timeout)
    7     refused (by the edge or the service; the reason is printed)
    8     offboard unreachable (no mission service / router to talk to)
    9     unknown robot (the service does not serve or has never seen it)
    ====  =====================================================================
"""

from __future__ import annotations

import json
import sys
import time
import uuid
from dataclasses import dataclass
from typing import Any

from hallnav.shared import keys
from hallnav.shared.errors import CommandError
from hallnav.shared.messages import Ack, Command, DecodeError, MissionReply, MissionRequest

EXIT_OK = 0
EXIT_ERROR = 1
EXIT_USAGE = 2
EXIT_UNKNOWN_DESTINATION = 3
EXIT_ROBOT_OFFLINE = 4
EXIT_NO_ROUTE = 5
EXIT_TIMEOUT = 6
EXIT_REFUSED = 7
EXIT_OFFBOARD_UNREACHABLE = 8
EXIT_UNKNOWN_ROBOT = 9

EXIT_CODES = {
    "ok": EXIT_OK,
    "bad_request": EXIT_USAGE,
    "unknown_destination": EXIT_UNKNOWN_DESTINATION,
    "robot_offline": EXIT_ROBOT_OFFLINE,
    "no_route": EXIT_NO_ROUTE,
    "timeout": EXIT_TIMEOUT,
    "refused": EXIT_REFUSED,
    "unknown_robot": EXIT_UNKNOWN_ROBOT,
}

EXIT_TABLE = """exit status:
  0  accepted              5  no route
  1  other error           6  timed out
  2  usage / bad request   7  refused (reason printed)
  3  unknown destination   8  offboard unreachable
  4  robot offline         9  unknown robot"""

FLEET_ROBOT = "all"  # requests about the whole fleet (close/open hallway) go to hallnav/all/mission/request
DEFAULT_CONNECT = "tcp/127.0.0.1:7447"


@dataclass
class Link:
    """How to reach the network: the common options of every operator command."""

    connect: str | None = None
    zenoh_config: str | None = None
    user: str | None = None
    password: str | None = None
    timeout: float = 5.0

    def session_config(self):
        from hallnav.shared.session import SessionConfig
        try:
            return SessionConfig(
                mode="client",
                connect=[self.connect] if self.connect else ([] if self.zenoh_config else [DEFAULT_CONNECT]),
                config_file=self.zenoh_config, user=self.user, password=self.password)
        except ValueError as exc:
            raise CommandError(str(exc), EXIT_USAGE) from None


class Operator:
    """An open session and the requests an operator makes with it."""

    def __init__(self, link: Link):
        from hallnav.shared.session import open_session
        self.link = link
        try:
            self.session = open_session(link.session_config())
        except RuntimeError as exc:
            raise CommandError(f"offboard unreachable: {exc}", EXIT_OFFBOARD_UNREACHABLE) from None

    def __enter__(self) -> Operator:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.session.close()

    def _alive(self, key: str, timeout: float = 1.0) -> bool:
        return any(reply.ok is not None for reply in self.session.liveliness().get(key, timeout=timeout))

    def request(self, robot: str, op: str, dest: str | None = None, hallway: int | None = None,
                timeout: float | None = None) -> MissionReply:
        """Ask the mission service; CommandError (with the exit code) unless it says ok."""
        from hallnav.shared.session import BYTES, payload_bytes
        timeout = self.link.timeout if timeout is None else timeout
        request = MissionRequest(robot=robot, op=op, dest=dest, hallway=hallway, id="",
                                 sender=f"cli-{uuid.uuid4().hex[:6]}")
        reply = None
        problem = ""
        for answer in self.session.get(keys.mission_request(robot), payload=request.pack(), encoding=BYTES,
                                       timeout=timeout):
            if answer.ok is None:
                problem = payload_bytes(answer.err).decode("utf-8", "replace")[:200]
                continue
            try:
                reply = MissionReply.decode(payload_bytes(answer.ok))
            except DecodeError as exc:
                problem = f"bad reply from the mission service: {exc}"
                continue
            break
        if reply is None:
            if not self._alive(keys.OFFBOARD_ALIVE):
                raise CommandError(f"offboard unreachable: no mission service is up ({keys.OFFBOARD_ALIVE} absent)",
                                   EXIT_OFFBOARD_UNREACHABLE)
            raise CommandError(f"timed out: the mission service did not answer {op} for {robot} within {timeout:g} s"
                               + (f" ({problem})" if problem else ""), EXIT_TIMEOUT)
        if not reply.ok:
            raise CommandError(f"{reply.code.replace('_', ' ')}: {reply.reason}",
                               EXIT_CODES.get(reply.code, EXIT_ERROR))
        return reply

    def edge_command(self, robot: str, kind: str, timeout: float | None = None) -> Ack:
        """Send a Command straight to the robot's edge; CommandError unless it accepted."""
        from hallnav.shared.session import BYTES, payload_bytes
        timeout = self.link.timeout if timeout is None else timeout
        command = Command(robot=robot, kind=kind, id=uuid.uuid4().hex[:16], t_ns=time.time_ns(), sender="cli")
        for answer in self.session.get(keys.cmd(robot), payload=command.pack(), encoding=BYTES, timeout=timeout):
            if answer.ok is None:
                continue
            try:
                ack = Ack.unpack(payload_bytes(answer.ok))
            except DecodeError:
                continue
            if not ack.accepted:
                raise CommandError(f"refused: robot {robot} refused {kind}: {ack.reason}", EXIT_REFUSED)
            return ack
        if not self._alive(keys.edge_alive(robot)):
            raise CommandError(f"robot offline: robot {robot} has no liveliness token ({keys.edge_alive(robot)})",
                               EXIT_ROBOT_OFFLINE)
        raise CommandError(f"timed out: robot {robot} did not acknowledge {kind} within {timeout:g} s", EXIT_TIMEOUT)

    def telemetry(self, robot: str | None, timeout: float | None = None) -> dict[tuple[str, str], dict]:
        """Latest telemetry values from the service: {(robot, kind): JSON object}."""
        from hallnav.shared.session import payload_bytes
        key = keys.telemetry_all(robot) if robot else keys.ANY_TELEMETRY
        out: dict[tuple[str, str], dict] = {}
        for answer in self.session.get(key, timeout=self.link.timeout if timeout is None else timeout):
            if answer.ok is None:
                continue
            try:
                sample_key = str(answer.ok.key_expr)
                out[(keys.robot_of(sample_key), keys.telemetry_kind_of(sample_key))] = json.loads(
                    payload_bytes(answer.ok))
            except ValueError:
                continue
        if not out:
            if not self._alive(keys.OFFBOARD_ALIVE):
                raise CommandError(f"offboard unreachable: no mission service is up ({keys.OFFBOARD_ALIVE} absent)",
                                   EXIT_OFFBOARD_UNREACHABLE)
            if robot:
                raise CommandError(f"unknown robot: the mission service has no telemetry for {robot!r}",
                                   EXIT_UNKNOWN_ROBOT)
        return out


# --- display ---------------------------------------------------------------------


def _fmt(value: Any, fmt: str = "{}", none: str = "-") -> str:
    return none if value is None else fmt.format(value)


def summary_lines(values: dict[tuple[str, str], dict]) -> list[str]:
    """One line per robot from its pose/mission/safety/health telemetry."""
    lines = []
    for robot in sorted({r for r, _ in values}):
        pose = values.get((robot, "pose"), {})
        mission = values.get((robot, "mission"), {})
        safety = values.get((robot, "safety"), {})
        health = values.get((robot, "health"), {})
        steps = mission.get("steps") or []
        step = mission.get("step")
        route = ""
        if mission.get("id"):
            route = (f" {mission['id']} -> {mission.get('dest')} step {_fmt(step, '{}')}/{len(steps)}"
                     f" replans {mission.get('replans', 0)}")
        reason = f" ({mission['reason']})" if mission.get("reason") else ""
        lines.append(
            f"{robot:<8} {'alive' if health.get('edge_alive') else 'OFFLINE':<7} link {health.get('link', '-'):<4} "
            f"{safety.get('mode', '-'):<9} hallway {_fmt(pose.get('hallway'), '{:>2}')} "
            f"conf {_fmt(pose.get('hallway_conf'), '{:.2f}')}  "
            f"mission {mission.get('state', '-')}{route}{reason}  "
            f"safety {safety.get('state', '-')}{(' ' + safety['reason']) if safety.get('reason') else ''}  "
            f"{_fmt(health.get('frame_hz'), '{:.1f}')} Hz infer {_fmt(health.get('infer_ms'), '{:.0f}')} ms "
            f"e2e {_fmt(health.get('e2e_ms'), '{:.0f}')} ms bad {health.get('decode_errors', 0)}")
    return lines


def watch(op: Operator, robot: str | None, once: bool, count: int | None, out=sys.stdout) -> int:
    """Live view of the telemetry keys (in place on a terminal), or N JSON lines."""
    import queue as queue_mod

    from hallnav.shared.session import payload_bytes

    if once:
        for line in summary_lines(op.telemetry(robot)):
            print(line, file=out)
        return EXIT_OK
    samples: queue_mod.Queue = queue_mod.Queue()  # not SimpleQueue: its get(timeout) can miss a signal (service.py)
    key = keys.telemetry_all(robot) if robot else keys.ANY_TELEMETRY
    subscriber = op.session.declare_subscriber(
        key, lambda s: samples.put((str(s.key_expr), payload_bytes(s))))
    try:
        if count is not None:
            deadline = time.monotonic() + op.link.timeout + count  # generous: 2 Hz per kind
            seen = 0
            while seen < count:
                try:
                    sample_key, payload = samples.get(timeout=max(0.0, deadline - time.monotonic()))
                except queue_mod.Empty:
                    raise CommandError(f"timed out: {seen} of {count} telemetry samples on {key}",
                                       EXIT_TIMEOUT) from None
                print(json.dumps({"key": sample_key, "value": json.loads(payload)}), file=out, flush=True)
                seen += 1
            return EXIT_OK
        latest: dict[tuple[str, str], dict] = {}
        try:
            latest.update(op.telemetry(robot, timeout=min(2.0, op.link.timeout)))
        except CommandError:
            pass
        tty = out.isatty()
        next_draw = 0.0
        while True:
            try:
                sample_key, payload = samples.get(timeout=0.25)
                latest[(keys.robot_of(sample_key), keys.telemetry_kind_of(sample_key))] = json.loads(payload)
            except (queue_mod.Empty, ValueError):
                pass
            if time.monotonic() >= next_draw:
                next_draw = time.monotonic() + 0.5
                lines = summary_lines(latest) or [f"waiting for telemetry on {key} ..."]
                if tty:
                    out.write("\x1b[H\x1b[2J" + time.strftime("%H:%M:%S  hallnav watch\n") + "\n".join(lines) + "\n")
                else:
                    out.write("\n".join(lines) + "\n")
                out.flush()
    finally:
        subscriber.undeclare()


def print_reply(reply: MissionReply, what: str, out=sys.stdout) -> None:
    text = f"{reply.robot}: {what}"
    if reply.mission:
        text += f" (mission {reply.mission}, {reply.state})"
    if reply.steps:
        text += ": " + " -> ".join(f"{s.hallway}{'' if s.turn == 'none' else ' ' + s.turn}" for s in reply.steps)
    if reply.reason:
        text += f" [{reply.reason}]"
    print(text, file=out)


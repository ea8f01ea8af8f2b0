"""The edge node: the edge loop on a Zenoh session (the only edge module importing zenoh).

    hallnav edge --config deploy/config/edge.yaml

It publishes on the robot's keys (hallnav.shared.keys): every prediction
(``edge/prediction``, QoS "latest"), the status (``edge/status``, 5 Hz and on
change), events (``edge/event``, reliable); it holds the liveliness token
``edge/alive``, serves ``edge/cmd`` (Command -> Ack) and watches the offboard's
liveliness (``hallnav/offboard/alive``) for the link-loss policy. With drive
type ``zenoh`` it also publishes ``drive/cmd_vel``. With drive type ``ros2``
(``Ros2Link``) it publishes the base's ``cmd_vel``, ``scan`` and ``pose`` and
subscribes to its ``odom`` on rmw_zenoh's keys (CDR, with rmw_zenoh's
attachment) or zenoh-bridge-ros2dds' (CDR alone); it declares no rmw_zenoh
liveliness tokens, so ``ros2 topic list`` does not show hallnav's topics
while ROS 2 subscribers still receive them.

Zenoh callbacks only decode and enqueue: a command that does not decode is
counted and refused on the spot (the Ack names the field); a decoded one is
queued with its query, and the loop replies once it has acted on it. On
SIGTERM / SIGINT the loop ends, the robot is stopped, a last status goes out
and the session is closed (systemd waits for that).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

import zenoh

from hallnav.edge.build import Parts, make_parts
from hallnav.edge.config import EdgeConfig, Ros2DriveConfig, SimCameraConfig
from hallnav.edge.drive import Ros2Drive, ros2_keys
from hallnav.edge.loop import EdgeLoop
from hallnav.shared import keys, ros2, systemd
from hallnav.shared import messages as M
from hallnav.shared.mapfile import Map
from hallnav.shared.ratelog import Throttled
from hallnav.shared.session import declare_publisher, open_session, payload_bytes

log = logging.getLogger(__name__)


class ZenohOutbox:
    """The loop's messages onto the robot's publishers."""

    def __init__(self, session: zenoh.Session, robot: str) -> None:
        self.pred = declare_publisher(session, keys.prediction(robot), "latest")
        self.stat = declare_publisher(session, keys.status(robot), "reliable")
        self.evt = declare_publisher(session, keys.event(robot), "event")
        self._session, self._robot = session, robot
        # declared on first use: only in guide mode
        self.guide_pub: zenoh.Publisher | None = None
        self.announce_pub: zenoh.Publisher | None = None
        self.sent = 0

    def prediction(self, msg: M.Prediction) -> None:
        self.pred.put(msg.pack())
        self.sent += 1

    def status(self, msg: M.EdgeStatus) -> None:
        self.stat.put(msg.pack())

    def event(self, msg: M.Event) -> None:
        self.evt.put(msg.pack())

    def guide(self, msg: M.GuideSteps) -> None:
        pub = self.guide_pub
        if pub is None:
            pub = self.guide_pub = declare_publisher(self._session, keys.guide(self._robot), "latest")
        pub.put(msg.pack())

    def announce(self, msg: M.Announcement) -> None:
        pub = self.announce_pub
        if pub is None:
            pub = self.announce_pub = declare_publisher(self._session, keys.announce(self._robot), "json")
        pub.put(msg.to_json())

    def undeclare(self) -> None:
        for pub in (self.pred, self.stat, self.evt, self.guide_pub, self.announce_pub):
            if pub is None:
                continue
            try:
                pub.undeclare()
            except Exception:  # already gone with the session
                pass


class Ros2Link:
    """A ROS 2 base's topics on this session: a publisher per outgoing topic, the odometry subscriber.

    On rmw_zenoh each put carries rmw_zenoh's attachment (sequence number,
    source timestamp, this publisher's random GID); through the bridge the CDR
    payload goes alone. Incoming odometry is accepted with or without one.
    """

    def __init__(self, session: zenoh.Session, cfg: Ros2DriveConfig) -> None:
        self.keys = ros2_keys(cfg)
        self.attach = cfg.transport == "rmw_zenoh"
        self.pubs: dict[str, zenoh.Publisher] = {}
        self.counters: dict[str, ros2.AttachmentCounter] = {}
        for name in ("cmd_vel", "scan", "pose"):
            if name in self.keys:
                self.pubs[name] = declare_publisher(session, self.keys[name], ros2.PROFILES[name])
                self.counters[name] = ros2.AttachmentCounter()
        self.odom_sub: zenoh.Subscriber | None = None

    def publish(self, name: str, payload: bytes) -> None:
        pub = self.pubs.get(name)
        if pub is None:
            return
        if self.attach:
            pub.put(payload, attachment=self.counters[name].next(time.time_ns()))
        else:
            pub.put(payload)

    def subscribe_odometry(self, session: zenoh.Session, drive: Ros2Drive) -> None:
        def on_odometry(sample: zenoh.Sample) -> None:
            try:
                drive.offer_odometry(payload_bytes(sample))   # decodes, counts a bad one; never raises
            except Exception as exc:  # belt and braces: nothing leaves a Zenoh callback
                log.warning("ros2 odometry callback: %s", exc)

        self.odom_sub = session.declare_subscriber(self.keys["odom"], on_odometry)

    def undeclare(self) -> None:
        for decl in [*self.pubs.values(), self.odom_sub]:
            try:
                if decl is not None:
                    decl.undeclare()
            except Exception:  # already gone with the session
                pass
        self.pubs.clear()
        self.odom_sub = None


class EdgeNode:
    """Owns the session, the declarations and the loop; ``run`` until stopped."""

    def __init__(self, cfg: EdgeConfig, map_: Map, lockstep: bool | None = None, parts: Parts | None = None,
                 recorder=None, parts_factory: Callable[..., Parts] | None = None) -> None:
        self.cfg = cfg
        self.map = map_
        self.robot = cfg.robot
        self.lockstep = cfg.sim.lockstep and cfg.uses_sim if lockstep is None else lockstep
        self._parts = parts
        self._parts_factory = parts_factory or make_parts
        self.recorder = recorder
        self.session: zenoh.Session | None = None
        self.loop: EdgeLoop | None = None
        self.decode_errors = 0
        self._bad_log = Throttled(log)
        self._cmd_key = keys.cmd(self.robot)   # replies name the concrete key, not a querier's wildcard
        self.stop_event = threading.Event()
        self._declared: list = []
        self._cmd_vel: zenoh.Publisher | None = None
        self.ros2: Ros2Link | None = None
        self.outbox: ZenohOutbox | None = None

    # -- set-up ---------------------------------------------------------------------

    def open(self) -> EdgeNode:
        self.session = open_session(self.cfg.zenoh)
        try:
            self._open_declarations(self.session)
        except BaseException:
            self.close()
            raise
        return self

    def _open_declarations(self, s: zenoh.Session) -> None:
        publish_cmd_vel = None
        if getattr(self.cfg.drive, "type", "") == "zenoh":
            cmd_vel = self._cmd_vel = declare_publisher(s, keys.cmd_vel(self.robot), "latest")
            publish_cmd_vel = cmd_vel.put
        if isinstance(self.cfg.drive, Ros2DriveConfig):
            link = self.ros2 = Ros2Link(s, self.cfg.drive)
            parts = self._parts or self._parts_factory(self.cfg, self.map, publish_ros2=link.publish)
            if not isinstance(parts.drive, Ros2Drive):
                raise TypeError(f"drive ros2: the parts factory made a {type(parts.drive).__name__}")
            link.subscribe_odometry(s, parts.drive)
            log.info("ros2 drive (%s): %s", self.cfg.drive.transport,
                     ", ".join(f"{name} on {key}" for name, key in link.keys.items()))
        else:
            parts = self._parts or self._parts_factory(self.cfg, self.map, publish_cmd_vel=publish_cmd_vel)
        self.parts = parts
        self.outbox = ZenohOutbox(s, self.robot)
        watchdog = systemd.Watchdog()
        tee = getattr(self.recorder, "tee", None)   # --record-mcap records events and statuses on their way out
        self.loop = EdgeLoop(self.cfg, self.map, parts.camera, parts.source, parts.drive,
                             self.outbox if tee is None else tee(self.outbox),
                             lockstep=self.lockstep, model_hash=parts.model_hash, recorder=self.recorder,
                             on_iteration=watchdog.kick, fix_source=parts.fixes, voice=parts.voice)
        parts.camera.connect()
        self._declared.append(s.declare_queryable(keys.cmd(self.robot), self._on_command, complete=True))
        self._declared.append(s.declare_subscriber(keys.cmd(self.robot), self._on_command_put))
        self._declared.append(s.declare_queryable(keys.events(self.robot), self._on_events_query, complete=True))
        self._declared.append(s.liveliness().declare_subscriber(keys.OFFBOARD_ALIVE, self._on_offboard_alive,
                                                                history=True))
        self._declared.append(s.liveliness().declare_token(keys.edge_alive(self.robot)))
        systemd.notify_ready(f"edge {self.robot}: map {self.map.name} ({self.map.hash}), model {parts.model_hash}")

    def _opened_loop(self) -> EdgeLoop:
        if self.loop is None:
            raise RuntimeError("EdgeNode is not open: call open() (or use it as a context manager) first")
        return self.loop

    # -- callbacks: decode and hand off, nothing else --------------------------------------

    def _on_command(self, query: zenoh.Query) -> None:
        try:
            cmd = M.Command.decode(payload_bytes(query))
            if cmd.robot != self.robot:
                raise M.DecodeError("Command", "robot", f"command for robot {cmd.robot!r}, this is {self.robot!r}")
        except Exception as exc:   # DecodeError, or anything else: counted and answered, never raised
            self._count_refused(f"query: {exc}")
            try:
                query.reply(self._cmd_key, M.Ack(robot=self.robot, id="", accepted=False,
                                                 reason=M.clip(f"bad command: {exc}")).pack())
            finally:
                query.drop()
            return

        def reply(ack: M.Ack, q: zenoh.Query = query) -> None:
            try:
                q.reply(self._cmd_key, ack.pack())
            finally:
                q.drop()

        self._opened_loop().submit_command(cmd, reply)

    def _on_events_query(self, query: zenoh.Query) -> None:
        """The recent events a mission service missed (it was down): a snapshot of the loop's ring, sent again."""
        try:
            ask = M.EventsRequest.decode(payload_bytes(query))
            if ask.robot != self.robot:
                raise M.DecodeError("EventsRequest", "robot", f"{ask.robot!r} on the key of {self.robot!r}")
            loop = self._opened_loop()
            for event in list(loop.recent_events):
                if event.boot != ask.boot or event.seq > ask.after:
                    query.reply(keys.events(self.robot), event.pack())
        except Exception as exc:   # DecodeError, or anything else: counted and answered, never raised
            self._count_refused(f"events query: {exc}")
            query.reply_err(M.clip(f"bad events request: {exc}").encode())
        finally:
            query.drop()

    def _on_command_put(self, sample: zenoh.Sample) -> None:
        """A command *put* (no reply possible): only the ones that make the robot safer, stop and estop."""
        try:
            cmd = M.Command.decode(payload_bytes(sample))
            if cmd.robot != self.robot:
                raise M.DecodeError("Command", "robot", f"{cmd.robot!r} on the key of {self.robot!r}")
        except Exception as exc:   # DecodeError, or anything else: counted, never raised
            self._count_refused(f"put: {exc}")
            return
        if cmd.kind not in ("stop", "estop"):
            self._count_refused(f"kind {cmd.kind!r}: a put carries only stop and estop; send the rest as a query")
            return
        self._opened_loop().submit_command(cmd)

    def _count_refused(self, why: str) -> None:
        self.decode_errors += 1
        if self.loop is not None:
            self.loop.decode_errors = self.decode_errors
        self._bad_log.warning("cmd", "refused a command %s", why)

    def _on_offboard_alive(self, sample: zenoh.Sample) -> None:
        self._opened_loop().set_offboard_alive(sample.kind == zenoh.SampleKind.PUT)

    # -- running ------------------------------------------------------------------------------

    def run(self, max_seconds: float | None = None, max_frames: int | None = None) -> int:
        """Iterate until ``stop_event``, the time/frame limit, or a finished camera; then stop the robot."""
        loop = self._opened_loop()
        t_end = None if max_seconds is None else time.monotonic() + max_seconds
        pace = (not self.lockstep) and isinstance(self.cfg.camera, SimCameraConfig)
        frames = 0
        try:
            while not self.stop_event.is_set():
                t0 = time.monotonic()
                loop.step()
                frames += 1
                if max_frames is not None and frames >= max_frames:
                    break
                if t_end is not None and time.monotonic() >= t_end:
                    break
                if getattr(self.parts.camera, "finished", False):
                    log.info("camera source finished")
                    break
                if pace:  # the sim camera does not wait for anything: hold the frame rate
                    left = loop.period_s - (time.monotonic() - t0)
                    if left > 0:
                        self.stop_event.wait(left)
        finally:
            loop.halt()
            try:
                loop.publish_status()
            except Exception as exc:  # the session may be half closed on a signal
                log.warning("last status not sent: %s", exc)
        return frames

    def close(self) -> None:
        """Stop the robot, then undeclare everything and close the session."""
        systemd.notify_stopping()
        if self.loop is not None:
            self.loop.halt()
            self.loop.close()
        parts = getattr(self, "parts", None)
        if parts is not None:
            try:
                parts.camera.disconnect()
            except Exception as exc:
                log.warning("camera disconnect failed: %s", exc)
        for decl in reversed(self._declared):
            try:
                decl.undeclare()
            except Exception:
                pass
        self._declared.clear()
        if self.outbox is not None:
            self.outbox.undeclare()
        if self._cmd_vel is not None:
            try:
                self._cmd_vel.undeclare()
            except Exception:
                pass
        if self.ros2 is not None:
            self.ros2.undeclare()
        if self.session is not None:
            self.session.close()
            self.session = None
        if self.recorder is not None:
            self.recorder.close()

    def __enter__(self) -> EdgeNode:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()


def run_node(cfg: EdgeConfig, map_: Map, lockstep: bool | None = None, max_seconds: float | None = None,
             recorder=None) -> int:
    """``hallnav edge``: the node until SIGTERM/SIGINT or ``max_seconds``."""
    node = EdgeNode(cfg, map_, lockstep=lockstep, recorder=recorder)
    systemd.install_stop_handlers(node.stop_event)
    node.open()
    try:
        frames = node.run(max_seconds=max_seconds)
        log.info("edge stopped after %d frames", frames)
    finally:
        node.close()
    return 0

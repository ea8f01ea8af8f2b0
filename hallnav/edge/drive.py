"""Drive backends behind one small interface, with the speed and acceleration limits applied last.

``Drive`` has ``send(v, w, dt)``, ``stop()``, ``close()``, ``observe(scan, ...)``
and odometry (``odometry_m``: distance travelled, ``yaw_rad``: unwrapped
heading, ``pose``: (x, y, yaw) in the odometry frame). Three real
implementations:

* ``SimDrive`` -- the simulator's robot body; ``send`` steps the simulation by
  ``dt`` (lockstep) and reports collisions.
* ``CmdVelDrive`` -- ``messages.CmdVel`` (msgpack) on ``keys.cmd_vel(robot)``
  for a real base. The node hands it a publish function, so this module stays
  free of zenoh. Odometry is dead-reckoned from the limited commands.
* ``Ros2Drive`` -- a ROS 2 base (hallnav.shared.ros2): ``geometry_msgs/Twist``
  (or ``TwistStamped``) commands out, the base's ``nav_msgs/Odometry`` in as
  the edge's odometry, and every frame the virtual scan as
  ``sensor_msgs/LaserScan`` and the pose as ``PoseWithCovarianceStamped``.
  The node hands it one ``publish(topic, payload)`` and feeds it the odometry
  payloads its subscriber receives.

``twist_cdr`` encodes a command as a CDR ``geometry_msgs/msg/Twist`` (what
zenoh-bridge-ros2dds and rmw_zenoh carry): 4-byte encapsulation header
``00 01 00 00`` (CDR little-endian) then six float64 -- linear x, y, z and
angular x, y, z -- 52 bytes. ``CmdVel`` itself is
``[v=1, robot, t_ns, seq, linear m/s, angular rad/s]`` as a msgpack map with
those field names.

``VelocityLimiter`` is the last thing every command passes: speed and turn-rate
caps, acceleration limits, braking at ``decel_mps2`` (at least the deceleration
the safety rule's stopping distance assumes).
"""

from __future__ import annotations

import collections
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from hallnav.edge.config import DriveConfig, Ros2DriveConfig
from hallnav.shared import ros2
from hallnav.shared.messages import CmdVel
from hallnav.shared.ratelog import Throttled

log = logging.getLogger(__name__)


def _approach(current: float, target: float, up: float, down: float) -> float:
    """Move ``current`` toward ``target`` by at most ``up`` (speeding up) or ``down`` (slowing)."""
    if target == current:
        return target
    speeding_up = abs(target) > abs(current) and (current == 0 or (target > 0) == (current > 0))
    step = up if speeding_up else down
    if target > current:
        return min(target, current + step)
    return max(target, current - step)


class VelocityLimiter:
    """Speed, turn-rate and acceleration limits; remembers the last output."""

    def __init__(self, cfg: DriveConfig) -> None:
        self.cfg = cfg
        self.v = 0.0
        self.w = 0.0

    def limit(self, v: float, w: float, dt: float) -> tuple[float, float]:
        c = self.cfg
        v = float(min(max(v, -c.max_reverse_mps), c.max_speed_mps))
        w = float(min(max(w, -c.max_turn_rate_radps), c.max_turn_rate_radps))
        dt = max(0.0, float(dt))
        self.v = _approach(self.v, v, c.accel_mps2 * dt, c.decel_mps2 * dt)
        self.w = _approach(self.w, w, c.angular_accel_radps2 * dt, c.angular_accel_radps2 * 2.0 * dt)
        return self.v, self.w

    def halt(self) -> None:
        """Zero at once (e-stop, shutdown): the base brakes as hard as it can."""
        self.v = self.w = 0.0


@dataclass
class DriveFeedback:
    collision: bool = False
    what: str = ""


class Drive:
    """Base of the drive backends."""

    name = "drive"

    def __init__(self) -> None:
        self.odometry_m = 0.0
        self.yaw_rad = 0.0
        self.pose = (0.0, 0.0, 0.0)  # dead-reckoned (x, y, yaw) in the odometry frame

    def _integrate(self, ds: float, dyaw: float) -> None:
        x, y, th = self.pose
        mid = th + dyaw / 2.0
        self.pose = (x + ds * math.cos(mid), y + ds * math.sin(mid), th + dyaw)

    def send(self, v: float, w: float, dt: float) -> DriveFeedback:
        raise NotImplementedError

    def stop(self) -> None:
        """Command zero velocity now."""

    def observe(self, scan, t_ns: int, range_max_m: float) -> None:
        """What the loop perceived this frame (``perception.Scan``, capture time); a ROS 2 base gets it."""

    def close(self) -> None:
        self.stop()


class SimDrive(Drive):
    """The simulator's body: each ``send`` advances the world by ``dt`` sim seconds."""

    name = "sim"

    def __init__(self, sim) -> None:
        super().__init__()
        self.sim = sim
        self._last_yaw = float(sim.body.odometry_yaw)
        self.collisions = 0

    def send(self, v: float, w: float, dt: float) -> DriveFeedback:
        # The body's wheel odometry (it drifts where the simulation is given an OdometryError), not its true pose.
        result = self.sim.step(v, w, dt)
        yaw = float(self.sim.body.odometry_yaw)
        dyaw, self._last_yaw = yaw - self._last_yaw, yaw
        self.yaw_rad += dyaw
        odometry = float(self.sim.body.odometry_m)
        self._integrate(math.copysign(odometry - self.odometry_m, v), dyaw)
        self.odometry_m = odometry
        collision = bool(getattr(result, "collision", False))
        self.collisions += collision
        return DriveFeedback(collision, str(getattr(result, "what", "") or ""))

    def stop(self) -> None:
        pass  # the body moves only when stepped


class CmdVelDrive(Drive):
    """Velocity commands for a real base through ``publish(bytes)`` (the node's Zenoh publisher)."""

    name = "zenoh"

    def __init__(self, robot: str, publish: Callable[[bytes], None]) -> None:
        super().__init__()
        self.robot = robot
        self.publish = publish
        self.seq = 0
        self.last: tuple[float, float] = (0.0, 0.0)

    def send(self, v: float, w: float, dt: float) -> DriveFeedback:
        self._put(v, w)
        self.odometry_m += abs(v) * dt
        self.yaw_rad += w * dt
        self._integrate(v * dt, w * dt)
        return DriveFeedback()

    def stop(self) -> None:
        self._put(0.0, 0.0)

    def _put(self, v: float, w: float) -> None:
        self.seq += 1
        self.last = (v, w)
        self.publish(CmdVel(robot=self.robot, t_ns=time.time_ns(), seq=self.seq, linear=float(v),
                            angular=float(w)).pack())


def twist_cdr(linear: float, angular: float) -> bytes:
    """A ROS 2 ``geometry_msgs/msg/Twist`` as CDR bytes (what zenoh-bridge-ros2dds and rmw_zenoh carry)."""
    return ros2.encode_twist(linear, angular)


def ros2_keys(cfg: Ros2DriveConfig) -> dict[str, str]:
    """The Zenoh key of each topic the drive uses (cmd_vel, odom, and scan, pose unless turned off)."""
    command = ros2.TWIST_STAMPED if cfg.cmd_vel_type == "twist_stamped" else ros2.TWIST
    topics = {"cmd_vel": (cfg.cmd_vel_topic, command), "odom": (cfg.odom_topic, ros2.ODOMETRY),
              "scan": (cfg.scan_topic, ros2.LASER_SCAN), "pose": (cfg.pose_topic, ros2.POSE_COV)}
    domain = ros2.domain_from_env() if cfg.domain_id is None else cfg.domain_id  # resolved at load already
    out = {}
    for name, (topic, msgtype) in topics.items():
        if not topic:
            continue
        if cfg.transport == "bridge":
            out[name] = ros2.bridge_key(cfg.namespace, topic)
        else:
            any_hash = "*" if name == "odom" and cfg.odom_hash == "any" else None
            out[name] = ros2.topic_key(domain, cfg.namespace, topic, msgtype, any_hash)
    return out


class Ros2Drive(Drive):
    """A ROS 2 base: Twist out, its Odometry in; the scan and pose out every frame.

    Odometry is the base's: each ``nav_msgs/Odometry`` reading adds the distance
    between it and the one before to ``odometry_m`` and the wrapped change of
    heading to ``yaw_rad``, and ``pose`` is the base's (x, y) in its odometry
    frame with that heading. While no reading has come for ``odom_timeout_s``
    (none yet, a dropped link, a base that publishes none) the drive
    dead-reckons from its commands like ``CmdVelDrive`` and says so once in
    the log; the first reading after the gap re-anchors (its jump is not
    counted as travel, the base's pose and heading are taken as they are).

    ``offer_odometry`` is what the node's Zenoh callback calls: it decodes and
    queues, counting and logging a bad payload; ``send`` (the loop's thread)
    applies the queued readings.
    """

    name = "ros2"

    def __init__(self, cfg: Ros2DriveConfig, publish: Callable[[str, bytes], None],
                 clock: Callable[[], float] = time.monotonic, wall_ns: Callable[[], int] = time.time_ns) -> None:
        super().__init__()
        self.cfg = cfg
        self.publish = publish
        self.clock = clock
        self.wall_ns = wall_ns
        self.last: tuple[float, float] = (0.0, 0.0)
        self.odometry_readings = 0
        self.bad_odometry = 0
        self.dead_reckoning = True  # until the base's first reading
        self._warned = False
        self._created_at = clock()
        self._pending: collections.deque[ros2.Odometry] = collections.deque(maxlen=1000)
        self._lock = threading.Lock()
        self._prev: ros2.Odometry | None = None
        self._last_reading_at: float | None = None
        self._bad_log = Throttled(log)

    # -- the node's callback thread: decode and queue, never raise -------------------------------

    def offer_odometry(self, payload: bytes) -> bool:
        """One Odometry payload from the base; False (counted, logged) if it does not decode."""
        try:
            odom = ros2.decode_odometry(payload)
        except Exception as exc:  # Ros2DecodeError, or anything else: a callback must not raise
            with self._lock:
                self.bad_odometry += 1
            self._bad_log.warning("odom", "ros2 drive: bad odometry payload: %s", exc)
            return False
        with self._lock:
            self._pending.append(odom)
            self._last_reading_at = self.clock()
        return True

    # -- the loop's thread --------------------------------------------------------------------------

    def send(self, v: float, w: float, dt: float) -> DriveFeedback:
        self._put_twist(v, w)
        self._update_odometry(v, w, dt)
        if self.cfg.pose_topic:
            x, y, yaw = self.pose
            self.publish("pose", ros2.encode_pose(x, y, yaw, self.wall_ns(), self.cfg.odom_frame))
        return DriveFeedback()

    def stop(self) -> None:
        self._put_twist(0.0, 0.0)

    def observe(self, scan, t_ns: int, range_max_m: float) -> None:
        if self.cfg.scan_topic:
            self.publish("scan", ros2.encode_laserscan(scan.bearing, scan.range, scan.hit, t_ns, self.cfg.base_frame,
                                                       range_max_m))

    def _put_twist(self, v: float, w: float) -> None:
        self.last = (float(v), float(w))
        if self.cfg.cmd_vel_type == "twist_stamped":
            payload = ros2.encode_twist_stamped(v, w, self.wall_ns(), self.cfg.base_frame)
        else:
            payload = ros2.encode_twist(v, w)
        self.publish("cmd_vel", payload)

    def _update_odometry(self, v: float, w: float, dt: float) -> None:
        with self._lock:
            readings = list(self._pending)
            self._pending.clear()
            last_at = self._last_reading_at
        for odom in readings:
            self._apply(odom)
        quiet_s = self.clock() - (self._created_at if last_at is None else last_at)
        if last_at is not None and quiet_s <= self.cfg.odom_timeout_s:
            return
        self.dead_reckoning = True
        if not self._warned and quiet_s > self.cfg.odom_timeout_s:   # a wrong topic, too: said once per gap
            self._warned = True
            log.warning("ros2 drive: no odometry on %s for %.1f s: dead-reckoning from the commands",
                        self.cfg.odom_topic, quiet_s)
        self.odometry_m += abs(v) * dt
        self.yaw_rad += w * dt
        self._integrate(v * dt, w * dt)

    def _apply(self, odom: ros2.Odometry) -> None:
        self.odometry_readings += 1
        prev = self._prev
        self._prev = odom
        if prev is None or self.dead_reckoning:
            if prev is not None:
                log.info("ros2 drive: odometry from %s is back", self.cfg.odom_topic)
            self.dead_reckoning = self._warned = False
            self.yaw_rad += math.remainder(odom.yaw - self.yaw_rad, 2 * math.pi)
        else:
            self.odometry_m += math.hypot(odom.x - prev.x, odom.y - prev.y)
            self.yaw_rad += math.remainder(odom.yaw - prev.yaw, 2 * math.pi)
        self.pose = (odom.x, odom.y, self.yaw_rad)

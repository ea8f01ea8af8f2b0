"""Drive backends behind one small interface, with the speed and acceleration limits applied last.

``Drive`` has ``send(v, w, dt)``, ``stop()``, ``close()`` and odometry
(``odometry_m``: distance travelled, ``yaw_rad``: unwrapped heading). Two real
implementations:

* ``SimDrive`` -- the simulator's robot body; ``send`` steps the simulation by
  ``dt`` (lockstep) and reports collisions.
* ``CmdVelDrive`` -- ``messages.CmdVel`` (msgpack) on ``keys.cmd_vel(robot)``
  for a real base. The node hands it a publish function, so this module stays
  free of zenoh. Odometry is dead-reckoned from the limited commands (a base
  that reports wheel odometry is a gap, see README).

For a ROS 2 base behind zenoh-bridge-ros2dds, ``twist_cdr`` encodes the same
command as a CDR ``geometry_msgs/msg/Twist``: 4-byte encapsulation header
``00 01 00 00`` (CDR little-endian) then six float64 -- linear x, y, z and
angular x, y, z -- 52 bytes. ``CmdVel`` itself is
``[v=1, robot, t_ns, seq, linear m/s, angular rad/s]`` as a msgpack map with
those field names.

``VelocityLimiter`` is the last thing every command passes: speed and turn-rate
caps, acceleration limits, braking at ``decel_mps2`` (at least the deceleration
the safety rule's stopping distance assumes).
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass

from hallnav.edge.config import DriveConfig
from hallnav.shared.messages import CmdVel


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

    def close(self) -> None:
        self.stop()


class SimDrive(Drive):
    """The simulator's body: each ``send`` advances the world by ``dt`` sim seconds."""

    name = "sim"

    def __init__(self, sim) -> None:
        super().__init__()
        self.sim = sim
        self._last_theta = _theta(sim.body.pose)
        self.collisions = 0

    def send(self, v: float, w: float, dt: float) -> DriveFeedback:
        result = self.sim.step(v, w, dt)
        theta = _theta(self.sim.body.pose)
        dyaw = math.atan2(math.sin(theta - self._last_theta), math.cos(theta - self._last_theta))
        self.yaw_rad += dyaw
        self._last_theta = theta
        odometry = float(self.sim.body.odometry_m)
        self._integrate(math.copysign(odometry - self.odometry_m, v), dyaw)
        self.odometry_m = odometry
        collision = bool(getattr(result, "collision", False))
        self.collisions += collision
        return DriveFeedback(collision, str(getattr(result, "what", "") or ""))

    def stop(self) -> None:
        pass  # the body moves only when stepped


def _theta(pose) -> float:
    for name in ("theta", "yaw", "heading"):
        if hasattr(pose, name):
            return float(getattr(pose, name))
    return float(pose[2])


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
    """A ROS 2 ``geometry_msgs/msg/Twist`` as CDR bytes (what zenoh-bridge-ros2dds carries)."""
    return b"\x00\x01\x00\x00" + struct.pack("<6d", float(linear), 0.0, 0.0, 0.0, 0.0, float(angular))

"""The edge's configuration: typed dataclasses built from deploy/config/edge.yaml.

Every number the edge acts on lives here with its unit in the name, is checked
once at load (``__post_init__``), and fails as one line naming the key::

    edge.yaml: edge.safety.decel_mps2: must be > 0, got -1.0

Implementations are chosen by ``type:`` (camera, perception, drive) through
``hallnav.shared.config.Registry``; see deploy/config/edge.yaml for a commented
example of every section.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from hallnav.edge.guide.config import GuideConfig
from hallnav.shared import keys, paths
from hallnav.shared.config import Registry, load_config
from hallnav.shared.config import non_negative as _non_negative
from hallnav.shared.config import positive as _positive
from hallnav.shared.session import SessionConfig

LINK_POLICIES = ("stop", "finish_hallway")


# --- camera -------------------------------------------------------------------


@dataclass
class CameraConfig:
    """Base of the camera sources; ``type`` picks the implementation."""

    type: str = ""


cameras = Registry(CameraConfig)


@cameras.register("v4l2")
@dataclass
class V4L2CameraConfig(CameraConfig):
    """A V4L2 device delivering raw UYVY (a Jetson CSI/USB camera), converted to 640x360 RGB."""

    type: str = "v4l2"

    device: str = "/dev/video0"
    width: int = 1920
    height: int = 1080
    fps: float = 30.0
    # "area": cv2.cvtColor + cv2.resize(INTER_AREA), paper A's path;
    # "decimate": every 3rd pixel pair, converted at 640x360 (faster, slightly aliased).
    convert: str = "decimate"

    def __post_init__(self) -> None:
        if self.convert not in ("area", "decimate"):
            raise ValueError(f"convert must be area or decimate, got {self.convert!r}")
        if self.width % 2 or self.width < 640 or self.height < 360:
            raise ValueError(f"width must be an even number >= 640 and height >= 360, got {self.width}x{self.height}")
        _positive("fps", self.fps)


@cameras.register("gstreamer")
@dataclass
class GStreamerCameraConfig(CameraConfig):
    """A GStreamer pipeline ending in appsink (needs OpenCV built with GStreamer)."""

    type: str = "gstreamer"

    pipeline: str = ("nvarguscamerasrc ! video/x-raw(memory:NVMM),width=1920,height=1080 ! "
                     "nvvidconv ! video/x-raw,width=640,height=360,format=BGRx ! videoconvert ! "
                     "video/x-raw,format=BGR ! appsink drop=true max-buffers=1")

    def __post_init__(self) -> None:
        if "appsink" not in self.pipeline:
            raise ValueError("pipeline must end in an appsink element")


@cameras.register("file")
@dataclass
class FileCameraConfig(CameraConfig):
    """A video file, played at ``fps`` (0: as fast as it decodes); ``loop`` restarts it."""

    type: str = "file"

    path: str = ""
    fps: float = 10.0
    loop: bool = False

    def __post_init__(self) -> None:
        if not self.path:
            raise ValueError("path must name a video file")
        _non_negative("fps", self.fps)


@cameras.register("folder")
@dataclass
class FolderCameraConfig(CameraConfig):
    """A folder of images (png/jpg), in name order, played at ``fps``."""

    type: str = "folder"

    path: str = ""
    fps: float = 10.0
    loop: bool = False

    def __post_init__(self) -> None:
        if not self.path:
            raise ValueError("path must name a folder of images")
        _non_negative("fps", self.fps)


@cameras.register("sim")
@dataclass
class SimCameraConfig(CameraConfig):
    """The simulator's camera; ``uyvy: true`` sends frames through the 1080p UYVY path."""

    type: str = "sim"

    uyvy: bool = False


@cameras.register("synthetic")
@dataclass
class SyntheticCameraConfig(CameraConfig):
    """A generated test pattern at ``fps`` (bench and tests); ``uyvy`` times the 1080p conversion."""

    type: str = "synthetic"

    fps: float = 30.0
    uyvy: bool = True
    convert: str = "decimate"

    def __post_init__(self) -> None:
        _non_negative("fps", self.fps)
        if self.convert not in ("area", "decimate"):
            raise ValueError(f"convert must be area or decimate, got {self.convert!r}")


# --- perception ---------------------------------------------------------------


@dataclass
class PerceptionConfig:
    """Base of the perception sources, with the filters both share."""

    type: str = ""
    confidence: float = 0.6  # localisation confidence gate (paper A)
    window: int = 10  # mode filter over this many confident outputs
    intersection_threshold: float = 0.5
    intersection_frames: int = 2  # consecutive frames above threshold = a detection
    persist_frames: float = 10.0  # an obstacle point stays this many frame periods after it was last seen
    # (1.5 s at 0.15 s: the network loses a person or chair close ahead for a second at a time)
    near_unseen_m: float = 0.6  # remembered obstacles closer than this to the robot centre are kept
    near_unseen_s: float = 10.0  # ...for this long whatever the network says there (0 m: off)

    def __post_init__(self) -> None:
        if not 0.0 <= self.confidence <= 1.0:
            raise ValueError(f"confidence must be in 0..1, got {self.confidence}")
        if self.window < 1:
            raise ValueError(f"window must be >= 1, got {self.window}")
        if not 0.0 < self.intersection_threshold < 1.0:
            raise ValueError(f"intersection_threshold must be in (0, 1), got {self.intersection_threshold}")
        if self.intersection_frames < 1:
            raise ValueError(f"intersection_frames must be >= 1, got {self.intersection_frames}")
        _non_negative("near_unseen_m", self.near_unseen_m)
        _non_negative("near_unseen_s", self.near_unseen_s)


perceptions = Registry(PerceptionConfig)


@perceptions.register("network")
@dataclass
class NetworkPerceptionConfig(PerceptionConfig):
    """The network, exported to ONNX (``hallnav export``), on hallnav.edge.inference."""

    type: str = "network"

    model: str = "models/default.onnx"
    threads: int = 1  # intra-op threads; 0: the runtime's default (on 2 CPU cores 1 is faster: no spin-waiting pool)
    # auto: the int8 model beside ``model`` (default.int8.onnx) where the CPU has int8 units (VNNI, AMX-INT8)
    # and the file exists, else fp32; fp32 | int8 to insist (see hallnav.edge.inference.choose_model).
    precision: str = "auto"

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.threads < 0:
            raise ValueError(f"threads must be >= 0, got {self.threads}")
        if self.precision not in ("auto", "fp32", "int8"):
            raise ValueError(f"precision is {self.precision!r}, expected auto, fp32 or int8")


@perceptions.register("sim_oracle")
@dataclass
class SimOraclePerceptionConfig(PerceptionConfig):
    """TEST/DEV TOOL ONLY: the simulator's ground-truth labels instead of the network.

    It lets control and safety be tested without the network; it needs the sim
    camera and is never what the closed-loop acceptance runs.
    """

    type: str = "sim_oracle"


# --- safety, control, drive ---------------------------------------------------


@dataclass
class SafetyConfig:
    """The protective-stop model and the rules' timeouts (DESIGN.md, Edge pipeline and safety)."""

    decel_mps2: float = 1.0  # braking deceleration the stopping distance assumes
    latency_s: float = 0.25  # perception + actuation latency
    stop_margin_m: float = 0.3  # kept free in front of the robot when stopped
    robot_width_m: float = 0.6  # a round robot: also its length (the front is half of it ahead)
    side_margin_m: float = 0.15  # swept corridor = robot width + 2 * margin (0.10 passed people 2-9 cm off)
    slow_zone_m: float = 1.0  # beyond the stopping distance: speed ramps down here
    creep_mps: float = 0.1  # lowest speed inside the slow zone
    stale_frames: float = 3.0  # no new prediction for this many frame periods -> stop
    teleop_timeout_s: float = 0.5  # teleop without a fresh deadman expires

    def __post_init__(self) -> None:
        for name in ("decel_mps2", "robot_width_m", "stale_frames", "teleop_timeout_s"):
            _positive(name, getattr(self, name))
        for name in ("latency_s", "stop_margin_m", "side_margin_m", "slow_zone_m", "creep_mps"):
            _non_negative(name, getattr(self, name))

    @property
    def corridor_half_width_m(self) -> float:
        return self.robot_width_m / 2.0 + self.side_margin_m


@dataclass
class ControlConfig:
    """The route executor: paper A §5's follow -> approach -> turn -> follow manoeuvre."""

    cruise_mps: float = 0.8
    turn_rate_radps: float = 0.6  # in-place turns at intersections
    max_turn_rate_radps: float = 1.0  # while following
    goal_weight: float = 0.5  # after a turn: goal bearing vs the map's hallway heading from odometry
    approach_m: float | None = None  # drive this far after an intersection detection; None: from the map
    # Added to the map-derived distance (marker -> intersection centre): the
    # robot's front crosses the marker half a robot ahead of its centre, minus
    # the detection lag of the intersection filter.
    approach_offset_m: float = 0.3
    approach_decel_mps2: float = 0.6  # brakes to stop at the end of the approach
    min_leg_m: float = 1.5  # an intersection is not detected closer than this after a turn
    # off_route needs this much driving since the localisation last agreed with the step: a robot
    # that stopped or turned in place cannot have changed hallway.
    off_route_travel_m: float = 1.0
    # After a turn the odometry says how far along the hallway the robot is: a detection before this
    # fraction of the way to the end marker is ignored, and none by this far past it is taken as one.
    min_end_fraction: float = 0.6
    overdue_m: float | None = 1.0
    turn_confirm_frames: int = 3  # confident frames of the next hallway that end a turn
    turn_confirm_window_deg: float = 10.0  # ...once the turn is within this of the map's angle
    # An exit less than this off straight on is driven into without turning in place first; any
    # other is turned to by its own heading from the map (two exits of one class are told apart).
    straight_within_deg: float = 15.0
    # No path this near the stop point (a person or a chair on it): the robot has arrived, that far short.
    stop_tolerance_m: float = 0.6
    # Also end a turn once odometry says the map's turn angle is done; the
    # filtered localisation then confirms the hallway on the way out.
    turn_by_odometry: bool = True

    def __post_init__(self) -> None:
        for name in ("cruise_mps", "turn_rate_radps", "max_turn_rate_radps"):
            _positive(name, getattr(self, name))
        if not 0.0 <= self.goal_weight <= 1.0:
            raise ValueError(f"goal_weight must be in 0..1, got {self.goal_weight}")
        if self.approach_m is not None:
            _non_negative("approach_m", self.approach_m)
        _non_negative("min_leg_m", self.min_leg_m)
        _non_negative("off_route_travel_m", self.off_route_travel_m)
        _non_negative("straight_within_deg", self.straight_within_deg)
        _non_negative("stop_tolerance_m", self.stop_tolerance_m)
        if self.turn_confirm_frames < 1:
            raise ValueError(f"turn_confirm_frames must be >= 1, got {self.turn_confirm_frames}")


@dataclass
class PositioningConfig:
    """Where along the hallway (hallnav.edge.positioning): the noise model of odometry and of each fix."""

    slip_sigma: float = 0.02  # odometry noise, metres per sqrt(metre)
    scale_sigma: float = 0.02  # prior of the odometry's scale error (1 sigma, relative)
    scale_walk: float = 0.0005  # how fast that scale may change, per sqrt(metre)
    intersection_sigma_m: float = 0.5  # an end-marker detection, as a fix at the marker
    wifi_sigma_m: float = 1.5
    min_scene_confidence: float = 0.5
    gate_sigma: float = 3.0  # fixes further than this many sigmas from the estimate are rejected
    fuse: bool = True  # false: place arrival by raw odometry since the turn (the baseline)
    scene_model: str = ""  # paper B's scene CNN (.onnx from hallnav train-scene); "": no scene fixes
    wifi_model: str = ""  # paper B's WiFi 1D-CNN (models/wifi.npz); "": no WiFi fixes
    wifi: dict = field(default_factory=dict)  # the robot's iw source (hallnav.edge.wifi.WifiConfig), with wifi_model

    def __post_init__(self) -> None:
        for name in ("slip_sigma", "scale_sigma", "scale_walk", "intersection_sigma_m", "wifi_sigma_m",
                     "gate_sigma"):
            _non_negative(name, getattr(self, name))
        if not (isinstance(self.min_scene_confidence, (int, float)) and 0.0 <= self.min_scene_confidence <= 1.0):
            raise ValueError(f"min_scene_confidence must be 0..1, got {self.min_scene_confidence!r}")
        if bool(self.wifi_model) != bool(self.wifi):
            raise ValueError("wifi_model needs wifi, the robot's iw source (wifi: {access_points: {ap_id: bssid}, "
                             "interface: wlan0}), and wifi needs wifi_model")
        if self.wifi:
            from hallnav.edge.wifi import WifiConfig

            WifiConfig.from_dict(self.wifi)


HEURISTICS = ("octile", "paper")


@dataclass
class PlannerConfig:
    """Local planning (hallnav.edge.costmap, hallnav.edge.pursuit): costmap, paper B's A*, pure pursuit."""

    costmap_size_m: float = 10.0  # the rolling window's side, centred on the robot
    resolution_m: float = 0.05
    lethal_margin_m: float = 0.0  # lethal within the safety corridor's half width plus this of an obstacle
    inflation_m: float = 0.5  # ...then the cost falls to nothing over this much more
    inflation_cost: float = 3.0  # extra cost per metre right at the lethal edge
    # Floor the camera has not seen: None (null) is not planned through; a number costs that much more per metre.
    unknown_cost: float | None = None
    path_bias: float = 0.2  # cheaper along the last path: no flip-flopping between two ways round
    alpha: float = 0.9  # paper B Eq. 9: g' = 1 + alpha (g - 1); 1: standard A*, 0: passability only
    heuristic: str = "octile"  # octile (admissible) | paper (Eq. 12 as printed: Manhattan + 1.414 diagonal)
    goal_distance_m: float = 3.0  # the local goal: this far along the executor's bearing
    min_progress_m: float = 0.5  # no candidate free: the reachable cell nearest it, if this much nearer
    escape_m: float = 0.5  # a robot inside lethal space plans from the nearest free cell this near
    min_lookahead_m: float = 0.6  # pure pursuit's carrot: speed x lookahead_time_s, within these
    max_lookahead_m: float = 1.5
    lookahead_time_s: float = 1.2
    rotate_to_heading_deg: float = 60.0  # the path starts further off than this: turn in place first
    min_turn_radius_m: float = 0.9  # regulated: on a tighter arc the speed scales down with the radius
    slow_near_m: float = 0.5  # regulated: an obstacle nearer the body than this, the speed scales with the gap
    wait_s: float = 4.0  # no path: wait this long for a passer-by before the first recovery
    look_deg: float = 40.0  # recovery: turn in place this far either side of the hallway (0: none)
    blocked_report_s: float = 20.0  # no path this long: report the hallway blocked (a "blocked" event)

    def __post_init__(self) -> None:
        for name in ("costmap_size_m", "resolution_m", "inflation_m", "goal_distance_m", "min_progress_m",
                     "min_lookahead_m", "max_lookahead_m", "lookahead_time_s", "rotate_to_heading_deg",
                     "min_turn_radius_m", "blocked_report_s"):
            _positive(name, getattr(self, name))
        for name in ("lethal_margin_m", "inflation_cost", "path_bias", "escape_m", "wait_s", "look_deg",
                     "slow_near_m"):
            _non_negative(name, getattr(self, name))
        if self.unknown_cost is not None:
            _non_negative("unknown_cost", self.unknown_cost)
        if not 0.0 <= self.alpha <= 1.0:
            raise ValueError(f"alpha must be in 0..1 (paper B Eq. 9), got {self.alpha}")
        if self.heuristic not in HEURISTICS:
            raise ValueError(f"heuristic is {self.heuristic!r}, expected one of {', '.join(HEURISTICS)}")
        if self.goal_distance_m >= self.costmap_size_m / 2:
            raise ValueError(f"goal_distance_m {self.goal_distance_m} must lie inside the costmap "
                             f"(< costmap_size_m / 2 = {self.costmap_size_m / 2})")
        if self.min_lookahead_m > self.max_lookahead_m:
            raise ValueError(f"min_lookahead_m {self.min_lookahead_m} is above max_lookahead_m {self.max_lookahead_m}")
        if not 20 <= self.costmap_size_m / self.resolution_m <= 1000:
            raise ValueError(f"costmap_size_m / resolution_m must give 20..1000 cells a side, got "
                             f"{self.costmap_size_m / self.resolution_m:.0f}")


@dataclass
class DriveConfig:
    """Base of the drive backends, with the limits applied last to every command."""

    type: str = ""
    max_speed_mps: float = 1.0
    max_reverse_mps: float = 0.0
    max_turn_rate_radps: float = 1.2
    accel_mps2: float = 0.8
    decel_mps2: float = 1.5  # braking for stops; >= safety.decel_mps2
    angular_accel_radps2: float = 3.0

    def __post_init__(self) -> None:
        for name in ("max_speed_mps", "max_turn_rate_radps", "accel_mps2", "decel_mps2", "angular_accel_radps2"):
            _positive(name, getattr(self, name))
        _non_negative("max_reverse_mps", self.max_reverse_mps)


drives = Registry(DriveConfig)


@drives.register("sim")
@dataclass
class SimDriveConfig(DriveConfig):
    """The simulator's robot body."""

    type: str = "sim"


@drives.register("zenoh")
@dataclass
class ZenohDriveConfig(DriveConfig):
    """CmdVel messages on hallnav/<robot>/drive/cmd_vel for a real base (see README)."""

    type: str = "zenoh"


ROS2_TRANSPORTS = ("rmw_zenoh", "bridge")
CMD_VEL_TYPES = ("twist", "twist_stamped")
ODOM_HASHES = ("exact", "any")


@drives.register("ros2")
@dataclass
class Ros2DriveConfig(DriveConfig):
    """A ROS 2 base: cmd_vel out, its nav_msgs/Odometry in, the virtual scan and pose out (hallnav.shared.ros2).

    ``transport: rmw_zenoh`` speaks rmw_zenoh's keys directly (ROS 2 Jazzy and later, no bridge);
    ``bridge`` uses zenoh-bridge-ros2dds' keys (the topic name alone) for a DDS-based base.
    Topic names resolve against ``namespace`` as in ROS (``/odom`` is absolute).
    """

    type: str = "ros2"
    transport: str = "rmw_zenoh"
    domain_id: int | None = None  # None: $ROS_DOMAIN_ID, else 0 (read once, at load)
    namespace: str = ""  # e.g. /robot1
    cmd_vel_topic: str = "cmd_vel"
    cmd_vel_type: str = "twist"  # twist | twist_stamped (ros2_control's diff_drive_controller on Jazzy)
    odom_topic: str = "odom"
    # exact: only Jazzy's nav_msgs/Odometry hash, as rmw_zenoh itself matches. any: subscribe with '*' for
    # the hash, for a base whose distro hashes Odometry differently but sends the same layout.
    odom_hash: str = "exact"
    odom_timeout_s: float = 0.5  # no odometry for this long: dead-reckon from the commands until it is back
    scan_topic: str = "scan"  # "" : do not publish the virtual scan
    pose_topic: str = "pose"  # "" : do not publish the pose
    base_frame: str = "base_link"  # frame of the scan and of stamped commands
    odom_frame: str = "odom"  # frame of the published pose

    def __post_init__(self) -> None:
        from hallnav.shared import ros2

        super().__post_init__()
        if self.transport not in ROS2_TRANSPORTS:
            raise ValueError(f"transport must be one of {', '.join(ROS2_TRANSPORTS)}, got {self.transport!r}")
        if self.cmd_vel_type not in CMD_VEL_TYPES:
            raise ValueError(f"cmd_vel_type must be one of {', '.join(CMD_VEL_TYPES)}, got {self.cmd_vel_type!r}")
        if self.odom_hash not in ODOM_HASHES:
            raise ValueError(f"odom_hash must be one of {', '.join(ODOM_HASHES)}, got {self.odom_hash!r}")
        if self.domain_id is None:
            try:
                self.domain_id = ros2.domain_from_env()
            except ValueError as exc:
                raise ValueError(f"domain_id is unset and {exc}") from None
        ros2.check_domain(self.domain_id)
        ros2.check_namespace(self.namespace)
        for name in ("cmd_vel_topic", "odom_topic", "scan_topic", "pose_topic"):
            topic = getattr(self, name)
            if topic or name in ("cmd_vel_topic", "odom_topic"):
                try:
                    ros2.check_topic(topic)
                except ValueError as exc:
                    raise ValueError(f"{name} {str(exc).removeprefix('topic ')}") from None
        _positive("odom_timeout_s", self.odom_timeout_s)
        for name in ("base_frame", "odom_frame"):
            if not getattr(self, name) or any(c.isspace() for c in getattr(self, name)):
                raise ValueError(f"{name} must be a frame id like base_link, got {getattr(self, name)!r}")


@dataclass
class SimConfig:
    """The simulated world behind the sim camera and sim body."""

    seed: int = 0  # crowd, furniture and lighting of a run
    world_seed: int = 0  # the building's look; the shipped network was trained on world 0
    pedestrians: int = 4
    furniture: int = 6  # tables and chairs placed along the hallways
    lockstep: bool = True  # step the sim by dt per frame: deterministic, CPU-independent
    dt: float = 0.15  # sim seconds per frame in lockstep
    start: list[float] | None = None  # [directed hallway ID, fraction]; None: the sim's choice
    # wheel odometry error, in multiples of a typical small differential-drive base's (hallnav.sim.body
    # OdometryError: ~1 % scale, slip, heading walk); 0: exact odometry
    odometry_drift: float = 0.0

    def __post_init__(self) -> None:
        _positive("dt", self.dt)
        _non_negative("odometry_drift", self.odometry_drift)
        if self.pedestrians < 0:
            raise ValueError(f"pedestrians must be >= 0, got {self.pedestrians}")
        if self.furniture < 0:
            raise ValueError(f"furniture must be >= 0, got {self.furniture}")
        if self.start is not None:
            if len(self.start) != 2 or not float(self.start[0]).is_integer() or not 0 <= self.start[1] <= 1:
                raise ValueError(f"start must be [hallway ID, fraction 0..1], got {self.start!r}")


@dataclass
class LoopConfig:
    """The edge loop's pace and deadline."""

    rate_hz: float = 10.0  # nominal frame rate; also the period the stale rule counts
    deadline_ms: float | None = None  # warn when an iteration takes longer; None: one period
    status_hz: float = 5.0

    def __post_init__(self) -> None:
        _positive("rate_hz", self.rate_hz)
        _positive("status_hz", self.status_hz)
        if self.deadline_ms is not None:
            _positive("deadline_ms", self.deadline_ms)

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


@dataclass
class CameraGeometry:
    """Where the camera sits (hallnav.shared.camera.CameraModel); must match the sim's for sim runs."""

    hfov_deg: float = 130.0
    mount_height_m: float = 0.50
    pitch_deg: float = 12.0
    forward_offset_m: float = 0.20

    def model(self):
        from hallnav.shared.camera import CameraModel

        return CameraModel(hfov_deg=self.hfov_deg, mount_height_m=self.mount_height_m,
                           pitch_deg=self.pitch_deg, forward_offset_m=self.forward_offset_m)


@dataclass
class EdgeConfig:
    """Everything ``hallnav edge`` needs; the ``edge:`` section of edge.yaml."""

    robot: str = "r1"
    map: str = "deploy/maps/default.yaml"
    zenoh: SessionConfig = field(default_factory=SessionConfig)
    camera: CameraConfig = field(default_factory=SimCameraConfig)
    geometry: CameraGeometry = field(default_factory=CameraGeometry)
    perception: PerceptionConfig = field(default_factory=NetworkPerceptionConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    positioning: PositioningConfig = field(default_factory=PositioningConfig)
    drive: DriveConfig = field(default_factory=SimDriveConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)
    guide: GuideConfig = field(default_factory=GuideConfig)
    offboard_link_policy: str = "stop"

    def __post_init__(self) -> None:
        keys.check_robot(self.robot)
        if self.offboard_link_policy not in LINK_POLICIES:
            raise ValueError(f"offboard_link_policy must be one of {', '.join(LINK_POLICIES)}, "
                             f"got {self.offboard_link_policy!r}")
        if self.drive.decel_mps2 < self.safety.decel_mps2:
            raise ValueError(f"drive: decel_mps2 {self.drive.decel_mps2} is below safety.decel_mps2 "
                             f"{self.safety.decel_mps2}; the stopping distance would be a lie")

    @property
    def uses_sim(self) -> bool:
        return isinstance(self.camera, SimCameraConfig) or isinstance(self.drive, SimDriveConfig)


EDGE_PATHS = ("map", "perception.model", "zenoh.config_file", "positioning.scene_model",
              "positioning.wifi_model", "guide.wav_dir")


def load_edge_config(path: str | Path | None = None, overrides: dict | None = None) -> EdgeConfig:
    """Load the ``edge:`` section of ``path`` (or the defaults when None), then apply overrides.

    ``overrides`` is a nested dict merged over the YAML (the CLI's --robot,
    --connect …); the merge happens before validation, so a bad override is
    reported like a bad file. Paths (map, model, Zenoh config file) follow
    hallnav.shared.config.load_config: relative to the file that names them,
    to the working directory on the command line, else the shipped files.
    """
    cfg = load_config(EdgeConfig, path, "edge", overrides, EDGE_PATHS)
    if isinstance(cfg.perception, NetworkPerceptionConfig):
        cfg.perception.model = str(paths.resolve(cfg.perception.model, paths.data_root()))
    return cfg

# hallnav edge configuration (hallnav/edge/config.py is the reference; every key
# is checked at load and a bad one fails as one line naming it).
#
#   hallnav edge --profile local                                # this file: sim camera + sim body, lockstep
#   hallnav edge --config deploy/config/edge.yaml --realtime    # the same at wall-clock pace (demos)
#
# On the robot: camera {type: v4l2}, drive {type: zenoh}, and zenoh.connect
# naming the router (the login is in the zenoh config file).
edge:
  robot: r1
  map: ../maps/default.yaml            # relative paths: from this file's folder

  zenoh:                               # hallnav.shared.session.SessionConfig
    config_file: ../zenoh/edge.json5   # a client of the router, logged in as "edge"
    connect: [tcp/127.0.0.1:7447]      # the hallnav router (overrides the file's endpoint)

  camera:
    type: sim                          # v4l2 | gstreamer | file | folder | sim | synthetic
    uyvy: false                        # sim: send frames through the 1080p UYVY conversion
    # type: v4l2
    # device: /dev/video0
    # width: 1920
    # height: 1080
    # fps: 30
    # convert: decimate                # decimate (~0.4 ms) | area (cvtColor + INTER_AREA, ~4 ms)
    # type: gstreamer
    # pipeline: "nvarguscamerasrc ! ... ! video/x-raw,format=BGR ! appsink drop=true max-buffers=1"
    # type: file                       # or folder
    # path: recordings/run1.mp4
    # fps: 10
    # loop: false

  geometry:                            # camera mount (hallnav.shared.camera.CameraModel); the sim uses it too
    hfov_deg: 130.0
    mount_height_m: 0.50
    pitch_deg: 12.0
    forward_offset_m: 0.20

  perception:
    type: network                      # network | sim_oracle (TEST/DEV ONLY: the sim's ground-truth labels)
    model: ../../models/default.onnx  # exported by ./run setup (hallnav export)
    threads: 1                         # intra-op threads (0: runtime default; 1 is fastest on 2 cores)
    precision: auto                    # auto: default.int8.onnx where the CPU has int8 units and it exists | fp32 | int8
    confidence: 0.6                    # localisation confidence gate (paper A)
    window: 10                         # mode of the last N confident localisations
    intersection_threshold: 0.5
    intersection_frames: 2             # consecutive frames above threshold = a detection
    persist_frames: 10                 # obstacles persist this many frame periods (the network
                                       # loses close obstacles for a second at a time)
    near_unseen_m: 0.6                 # ...and within 0.6 m of the robot centre (0.3 m ahead of its
    near_unseen_s: 10                  # front) its "free" does not clear a remembered obstacle for 10 s

  safety:
    decel_mps2: 1.0                    # stopping distance = v^2/(2a) + v*latency + stop_margin
    latency_s: 0.25
    stop_margin_m: 0.3
    robot_width_m: 0.6                 # swept corridor = width + 2*side_margin
    side_margin_m: 0.15                # 0.10 let the robot pass people 2-9 cm off (eval-routes)
    slow_zone_m: 1.0                   # speed ramps down this far before the stopping distance
    creep_mps: 0.1
    stale_frames: 3                    # no new prediction for 3 frame periods -> stop
    teleop_timeout_s: 0.5              # teleop without a fresh deadman -> stop

  control:                             # the route executor (paper A section 5)
    cruise_mps: 0.8
    turn_rate_radps: 0.6               # in-place turns at intersections
    max_turn_rate_radps: 1.0
    goal_weight: 0.5                   # after a turn: goal point vs the map's hallway heading (odometry)
    approach_m: null                   # after an intersection detection; null: marker-to-centre from the map
    approach_offset_m: 0.3             # the front crosses the marker half a robot ahead of the centre
    approach_decel_mps2: 0.6           # brake to stop at the intersection centre
    min_leg_m: 1.5
    off_route_travel_m: 1.0            # off_route only after driving this far since localisation agreed
    min_end_fraction: 0.6              # after a turn: ignore detections before 60 % of the way to the end
    overdue_m: 1.0                     # ...and take the end as reached 1 m past where the map puts it
    turn_confirm_frames: 3
    turn_confirm_window_deg: 10.0      # a confirmed turn ends within this of the map's angle
    straight_within_deg: 15.0          # exits nearer straight on than this: no turn in place
    stop_tolerance_m: 0.6              # no path this near the stop point: arrived, that far short
    turn_by_odometry: true

  planner:                             # local planning: rolling costmap, paper B's A*, pure pursuit
    costmap_size_m: 10.0               # the window follows the robot (odometry frame)
    resolution_m: 0.05
    lethal_margin_m: 0.0               # lethal: within the safety corridor's half width + this of an obstacle
    inflation_m: 0.5                   # ...then the cost falls off over this much more
    inflation_cost: 3.0
    unknown_cost: null                 # unseen floor: null = not planned through; a number = extra cost
    path_bias: 0.2                     # the last path is cheaper: no flip-flopping round an obstacle
    alpha: 0.9                         # paper B Eq. 9 (1: standard A*; 0: passability only)
    heuristic: octile                  # octile | paper (Eq. 12 as printed; inadmissible)
    goal_distance_m: 3.0               # the local goal, along the goal point's bearing
    min_progress_m: 0.5                # none free there: the reachable floor nearest it, if this much nearer
    escape_m: 0.5
    min_lookahead_m: 0.6               # pure pursuit's carrot: speed x lookahead_time_s within these
    max_lookahead_m: 1.5
    lookahead_time_s: 1.2
    rotate_to_heading_deg: 60.0        # a path starting further off: turn in place first
    min_turn_radius_m: 0.9             # slower on tighter arcs
    slow_near_m: 0.5                   # ...and with an obstacle nearer the body than this (0: off)
    wait_s: 4.0                        # no path: wait for a passer-by this long...
    look_deg: 40.0                     # ...then turn in place this far either side to look
    blocked_report_s: 20.0             # ...and report the hallway blocked after this long

  positioning:                         # where along the hallway: odometry fused with end markers, scene, WiFi
    fuse: true                         # false: place arrival by raw odometry since the turn
    slip_sigma: 0.02                   # odometry noise, m per sqrt(m)
    scale_sigma: 0.02                  # prior of the odometry's scale error (relative); it is learnt
    scale_walk: 0.0005                 # how fast that scale may change, per sqrt(m)
    intersection_sigma_m: 0.5          # an end-marker detection as a fix at the marker
    wifi_sigma_m: 1.5                  # a WiFi position (the shipped model's test error)
    min_scene_confidence: 0.5          # scene blocks less sure than this are ignored
    gate_sigma: 3.0                    # fixes further off than this many sigmas are rejected (counted)
    scene_model: ""                    # paper B's scene CNN, e.g. models/scene.onnx (hallnav train-scene)
    wifi_model: ""                     # paper B's WiFi 1D-CNN, e.g. models/wifi.npz, with wifi: below
    wifi: {}                           # the robot's iw source, e.g. {access_points: {ap-sw: "aa:bb:cc:dd:ee:01"},
                                       #   interface: wlan0, mode: scan}; hallnav.edge.wifi.WifiConfig

  drive:
    type: sim                          # sim | zenoh (CmdVel on hallnav/<robot>/drive/cmd_vel) | ros2
    max_speed_mps: 1.0
    max_reverse_mps: 0.0
    max_turn_rate_radps: 1.2
    accel_mps2: 0.8
    decel_mps2: 1.5                    # must be >= safety.decel_mps2
    angular_accel_radps2: 3.0
  # A ROS 2 base (Jazzy+ with rmw_zenoh: no bridge; zenoh.connect names the ROS 2 router, rmw_zenohd,
  # e.g. tcp/127.0.0.1:7447, mode client). The limits above apply to it too.
  # drive:
  #   type: ros2
  #   transport: rmw_zenoh             # rmw_zenoh | bridge (zenoh-bridge-ros2dds: key = topic name, no attachment)
  #   domain_id: null                  # null: $ROS_DOMAIN_ID, else 0
  #   namespace: /robot1               # topics below resolve against it; /odom would be absolute
  #   cmd_vel_topic: cmd_vel           # out: geometry_msgs/msg/Twist ...
  #   cmd_vel_type: twist              # ... or twist_stamped (ros2_control's diff_drive_controller)
  #   odom_topic: odom                 # in: nav_msgs/msg/Odometry, the edge's odometry
  #   odom_hash: exact                 # exact | any (a base whose distro hashes Odometry differently)
  #   odom_timeout_s: 0.5              # no odometry this long: dead-reckon from the commands
  #   scan_topic: scan                 # out, every frame: sensor_msgs/msg/LaserScan ("" : off)
  #   pose_topic: pose                 # out, every frame: geometry_msgs/msg/PoseWithCovarianceStamped ("" : off)
  #   base_frame: base_link            # the scan's frame (and stamped commands')
  #   odom_frame: odom                 # the pose's frame

  sim:
    seed: 0                            # crowd, furniture, lighting noise
    world_seed: 0                      # the building's look: the network was trained on world 0
    pedestrians: 4
    furniture: 6                       # tables and chairs along the hallways
    lockstep: true                     # step the sim by dt per frame (deterministic); --realtime overrides
    dt: 0.15
    start: [1, 0.2]                    # [directed hallway ID, fraction]
    odometry_drift: 0.0                # wheel odometry error in multiples of a small base's (1: ~1 % scale)

  loop:
    rate_hz: 10                        # nominal frame rate; the stale rule counts its periods
    deadline_ms: null                  # warn above this; null: one period
    status_hz: 5

  guide:                               # guide mode (paper B): walking pace, distances in steps, a voice
    enabled: false
    walking_speed_mps: 0.45            # caps route following and teleop (paper B's robot: 45 cm/s)
    step_m: 0.4                        # one step: distances are spoken in these
    voice: none                        # none (publish only) | espeak (the speaker) | wav (files in wav_dir)
    wav_dir: ""
    espeak_voice: en                   # espeak-ng --voices lists them
    words_per_min: 160
    muted: false                       # also: hallnav mute r1 / hallnav unmute r1
    min_interval_s: 1.5                # between two announcements; a stop does not wait
    repeat_s: 8.0                      # the same words not again within this
    change_steps: 2                    # a distance is news when it changed by this many steps
    obstacle_steps: 8                  # obstacles nearer than this are announced
    turn_notice_steps: 8               # "turning left in 5 steps" from this near
    safety_source: true                # the walkable floor's end and named obstacles stop the robot too

  offboard_link_policy: stop           # stop | finish_hallway

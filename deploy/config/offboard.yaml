# The mission service (`hallnav offboard --config deploy/config/offboard.yaml`).
# Relative paths are taken from this file's folder. `--profile local` runs it on
# this machine (router on tcp/127.0.0.1:7447, log in ~/.local/state/hallnav/).
offboard:
  map: ../maps/default.yaml
  # "any": serve every robot whose edge appears on the network; or a list: [r1, r2]
  robots: any
  # SQLite log of missions, events and operator commands; a restarted service
  # resumes the missions that were underway from it. Its folder must exist
  # (systemd's StateDirectory makes /var/lib/hallnav); --db FILE overrides it.
  db: /var/lib/hallnav/offboard.db
  zenoh:
    config_file: ../zenoh/offboard.json5
  telemetry_hz: 2.0        # per-robot JSON telemetry (plus on change)
  fleet_hz: 1.0            # hallnav/fleet/telemetry
  dispatch_timeout_s: 2.0  # how long an edge has to acknowledge a command
  link_timeout_s: 2.0      # no edge status for this long: link "down"
  offline_fail_s: 600.0    # a mission paused because its robot went offline fails after this
  resume_wait_s: 1.0       # after a robot reappears, wait this long for a localisation, then re-send the remaining steps
  replan:
    confidence: 0.8        # a prediction counts when its hallway confidence is at least this
    persistence: 5         # consecutive confident off-route predictions before a replan
    cooldown_s: 3.0        # at most one replan per this many seconds
    travel_m: 1.0          # ...counting only after the robot drove this far since localisation agreed
    # An edge that finds no path through its hallway for a while sends a "blocked" event: the
    # hallway (both directions) is then avoided like a closed one for this long, and the robot's
    # mission is re-planned around it, turning back first. Not kept across a restart.
    blocked_ttl_s: 300.0

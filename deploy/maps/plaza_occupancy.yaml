# The plaza's occupancy grid, in ROS map_server's format (hallnav.shared.occupancy):
# 32 m x 22 m at 0.1 m/px; walls round a 30 m x 20 m plaza with gates west, east and north,
# pillars, two planters, benches, and a fenced-off works area left unknown (grey).
image: plaza.pgm
resolution: 0.1
origin: [-1.0, -1.0, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
mode: trinary

# A small open plaza (30 m x 20 m): three gates (west 1, east 3, north 4) and the
# crossing in the middle (2). The hallways are the ways across; the metric path
# round the pillars, planters and benches is planned on the occupancy grid
# (hallnav route prints it, hallnav map render --path draws it).
map: plaza
occupancy: plaza_occupancy.yaml
intersections:
  - {id: 1, xy: [0.0, 10.0]}
  - {id: 2, xy: [15.0, 10.0]}
  - {id: 3, xy: [30.0, 10.0]}
  - {id: 4, xy: [15.0, 20.0]}
hallways:
  - {ids: [1, 2], from: 1, to: 2, width: 6.0}
  - {ids: [3, 4], from: 2, to: 3, width: 6.0}
  - {ids: [5, 6], from: 2, to: 4, width: 6.0}
places:
  - {name: cafe, hallway: 3, at: 0.75}
  - {name: fountain_steps, hallway: 1, at: 0.3}

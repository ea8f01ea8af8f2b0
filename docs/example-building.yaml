# A worked example for docs/your-building.md: one floor of an office building.
# A corridor loop round an atrium (its north side bows out), and a dead-end spur
# to the stairs. Metres, x east, y north, origin at the entrance hall's centre.
map: example-building
intersections:
  - {id: 1, xy: [0.0, 0.0]}       # entrance hall
  - {id: 2, xy: [24.0, 0.0]}      # east corridor meets the spur to the stairs
  - {id: 3, xy: [24.0, 16.0]}     # north-east corner
  - {id: 4, xy: [0.0, 16.0]}      # north-west corner
  - {id: 5, xy: [38.0, 0.0]}      # stairs (dead end)
hallways:
  - {ids: [1, 2], from: 1, to: 2, width: 2.4}                        # south corridor
  - {ids: [3, 4], from: 2, to: 3, width: 2.0}                        # east corridor
  - {ids: [5, 6], from: 3, to: 4, width: 2.0, via: [[12.0, 19.0]]}   # north corridor, bowed round the atrium
  - {ids: [7, 8], from: 4, to: 1, width: 2.4}                        # west corridor
  - {ids: [9, 10], from: 2, to: 5, width: 1.8}                       # spur to the stairs
places:
  - {name: reception, hallway: 1, at: 0.2}
  - {name: room-101, hallway: 3, at: 0.5}
  - {name: kitchen, hallway: 6, at: 0.7}
  - {name: stairs, hallway: 9, at: 0.9}

# The default hallnav map: the walkways around one building (15 physical
# hallways, 30 directed IDs). A 3x3 grid of outdoor hallways, a curved walkway
# on the east side closing a loop 3-10-9-6-3, and a dead-end spur to a plaza.
# Coordinates in metres, x east, y north. Check it with `hallnav map check`,
# draw it with `hallnav map render deploy/maps/default.yaml -o map.png`.
map: cs-building
intersections:
  - {id: 1, xy: [0.0, 0.0]}
  - {id: 2, xy: [18.0, 0.0]}
  - {id: 3, xy: [36.0, 0.0]}
  - {id: 4, xy: [0.0, 14.0]}
  - {id: 5, xy: [18.0, 14.0]}
  - {id: 6, xy: [36.0, 14.0]}
  - {id: 7, xy: [0.0, 28.0]}
  - {id: 8, xy: [18.0, 28.0]}
  - {id: 9, xy: [36.0, 28.0]}
  - {id: 10, xy: [52.0, 14.0]}
  - {id: 11, xy: [64.0, 14.0]}
hallways:
  - {ids: [1, 2], from: 1, to: 2, width: 3.0}
  - {ids: [3, 4], from: 2, to: 3, width: 3.0}
  - {ids: [5, 6], from: 4, to: 5, width: 2.5}
  - {ids: [7, 8], from: 5, to: 6, width: 2.5}
  - {ids: [9, 10], from: 7, to: 8, width: 3.5}
  - {ids: [11, 12], from: 8, to: 9, width: 3.5}
  - {ids: [13, 14], from: 1, to: 4, width: 3.0}
  - {ids: [15, 16], from: 4, to: 7, width: 3.0}
  - {ids: [17, 18], from: 2, to: 5, width: 2.5}
  - {ids: [19, 20], from: 5, to: 8, width: 2.5}
  - {ids: [21, 22], from: 3, to: 6, width: 3.0}
  - {ids: [23, 24], from: 6, to: 9, width: 3.0}
  - {ids: [25, 26], from: 3, to: 10, width: 3.0, via: [[42.0, 0.5], [47.0, 3.0], [50.5, 8.0]]}
  - {ids: [27, 28], from: 10, to: 9, width: 3.0, via: [[50.5, 20.0], [47.0, 25.0], [42.0, 27.5]]}
  - {ids: [29, 30], from: 10, to: 11, width: 4.0}
places:
  - {name: library, hallway: 3, at: 0.6}
  - {name: cafe, hallway: 10, at: 0.5}
  - {name: lab, hallway: 19, at: 0.4}
  - {name: lecture-hall, hallway: 23, at: 0.7}
  - {name: plaza, hallway: 29, at: 0.9}
  - {name: entrance, hallway: 13, at: 0.3}
# WiFi access points for positioning (paper B): ceiling units inside the buildings
# beside the walkways, one on the plaza facade (tx power: EIRP, dBm). Not part of
# the map's hash; the simulator's RSSI comes from them (hallnav/sim/wifi.py).
access_points:
  - {id: ap-sw, xy: [9.0, 4.0], tx_power_dbm: 20.0}
  - {id: ap-nw, xy: [4.0, 24.0], tx_power_dbm: 20.0}
  - {id: ap-ne, xy: [27.0, 22.0], tx_power_dbm: 20.0}
  - {id: ap-mid, xy: [22.0, 10.5], tx_power_dbm: 17.0}
  - {id: ap-se, xy: [53.0, 4.0], tx_power_dbm: 20.0}
  - {id: ap-east, xy: [45.0, 14.0], tx_power_dbm: 20.0}
  - {id: ap-plaza, xy: [60.0, 17.0], tx_power_dbm: 23.0}

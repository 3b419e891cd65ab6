# Aggregation-based data ferrying (paper, section IV): four vehicles held 1.5 m above the corners of a
# 2.50 x 1.50 m rectangle; pairs on adjacent corners meet at secret, scheduled points of the edge's
# ellipsoid (eq. 9), swap their data and return. No coordination message is ever sent.
# The schedule's secret is read from the environment (HAIL_AGGREGATION_SECRET, at least 16 bytes) or from
# the file named by algorithm.params.secret_file; never put it in this file. For example:
#   HAIL_AGGREGATION_SECRET=$(head -c 24 /dev/urandom | base64) hail run examples/aggregation.yaml
world:
  origin: {lat_deg: -37.9105, lon_deg: 145.1363, alt_m: 60.0}
  geofence:   # the ellipsoids reach 0.375 m across the long edges and 0.25 m above and below
    polygon: [[-1.0, -1.0], [3.5, -1.0], [3.5, 2.5], [-1.0, 2.5]]
    altitude_min_m: 0.5
    altitude_max_m: 2.5
  limits: {max_speed_m_s: 2.0, max_vertical_speed_m_s: 1.0}
  comms: {model: disk, range_m: 0.5, horizontal: false}   # data moves only between a pair that has met

defaults:
  driver: sim

vehicles:   # vehicle i serves ground node i; they start on the ground below their corners
  - {id: uav1, start: [0.0, 0.0, 0.0]}
  - {id: uav2, start: [2.5, 0.0, 0.0]}
  - {id: uav3, start: [2.5, 1.5, 0.0]}
  - {id: uav4, start: [0.0, 1.5, 0.0]}

ground_nodes:   # in order around the rectangle: edges 0 and 2 are the long sides
  - {id: user1, position: [0.0, 0.0, 0.0]}
  - {id: user2, position: [2.5, 0.0, 0.0]}
  - {id: user3, position: [2.5, 1.5, 0.0]}
  - {id: user4, position: [0.0, 1.5, 0.0]}

algorithm:
  name: aggregation
  params:
    altitude_m: 1.5
    attraction_gain: 440.0     # fitted on the 1.25 x 0.75 m rectangle (docs/aggregation.md)
    repulsion_gain: 440.0      # tied to the attraction gain
    max_speed_m_s: 2.0
    exchange_range_m: 0.35
    return_tolerance_m: 0.035   # fitted with the gain
    safety_distance_m: 0.25
    wait_max_s: 1.0

run:
  duration_s: 120
  seed: 7
  launch: {altitude_m: 1.5, separation_m: 0.0, stagger_s: 0.5}

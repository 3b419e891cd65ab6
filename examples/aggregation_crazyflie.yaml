# Aggregation-based data ferrying (paper, section IV) on four Crazyflies through cflib:
# examples/aggregation.yaml with the driver lines changed and nothing else (the same 2.50 x 1.50 m
# rectangle at 1.5 m, the same field, schedule and thresholds). As in the paper's flights, two Crazyflies
# per radio: here two emulators, one per URI prefix (udp://127.0.0.1:1985x and :1986x).
#
#   shell 1:  hail emulate crazyflie --count 2 --base-port 19850 --start 0,0 --start 2.5,0
#   shell 2:  hail emulate crazyflie --count 2 --base-port 19860 --start 2.5,1.5 --start 0,1.5
#   shell 3:  HAIL_AGGREGATION_SECRET=$(head -c 24 /dev/urandom | base64) hail run examples/aggregation_crazyflie.yaml
#
# The emulators boot the Crazyflies on the ground below their corners; the launch takes them to 1.5 m.
# On real Crazyflies use two Crazyradios on different channels, two Crazyflies each
# (radio://0/80/2M/E7E7E7E701, radio://0/80/2M/E7E7E7E702, radio://1/100/2M/E7E7E7E703,
# radio://1/100/2M/E7E7E7E704) and a position system: the paper's motion capture (docs/crazyflie.md).
# The schedule's secret comes from the environment (HAIL_AGGREGATION_SECRET) or algorithm.params.secret_file,
# never from this file.
world:
  origin: {lat_deg: -37.9105, lon_deg: 145.1363, alt_m: 60.0}
  geofence:   # the ellipsoids reach 0.375 m across the long edges and 0.25 m above and below
    polygon: [[-1.0, -1.0], [3.5, -1.0], [3.5, 2.5], [-1.0, 2.5]]
    altitude_min_m: 0.5
    altitude_max_m: 2.5
  limits: {max_speed_m_s: 2.0, max_vertical_speed_m_s: 1.0}
  comms: {model: disk, range_m: 0.5, horizontal: false}   # data moves only between a pair that has met

defaults:
  driver: crazyflie

vehicles:   # vehicle i serves ground node i; two per radio (URI prefix)
  - {id: uav1, address: "udp://127.0.0.1:19850"}
  - {id: uav2, address: "udp://127.0.0.1:19851"}
  - {id: uav3, address: "udp://127.0.0.1:19860"}
  - {id: uav4, address: "udp://127.0.0.1:19861"}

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

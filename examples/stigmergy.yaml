# Stigmergic data ferrying (paper, section III): two ferries, four users on a 6 m square,
# the parameters of Table I (N = 2): speeds 0.1..0.5 m/s, pheromone decay T = 45 s.
# The same file runs on emulated or real vehicles by changing `defaults.driver` (plus addresses).
world:
  origin: {lat_deg: -34.9285, lon_deg: 138.6007, alt_m: 50.0}
  geofence:
    polygon: [[-2, -2], [8, -2], [8, 8], [-2, 8]]
    altitude_min_m: -0.5
    altitude_max_m: 5.0
  limits: {max_speed_m_s: 0.5}
  comms: {model: disk, range_m: 0.2}   # the flights limited contact to 0.2 m horizontally

defaults:
  driver: sim

vehicles:   # start airborne, layered 1 m apart in altitude (sim: a start above ground is flying)
  - {id: ferry1, start: [0.0, 1.0, 2.0]}
  - {id: ferry2, start: [6.0, 4.0, 1.0]}

ground_nodes:   # traversed in this order
  - {id: user1, position: [0, 0, 0]}
  - {id: user2, position: [0, 6, 0]}
  - {id: user3, position: [6, 6, 0]}
  - {id: user4, position: [6, 0, 0]}

algorithm:
  name: stigmergy
  params: {s_min: 0.1, s_max: 0.5, decay_s: 45, packet_period_s: 1.0}

run:
  duration_s: 900
  seed: 7
  launch: {altitude_m: 1.0, separation_m: 1.0}

# Stigmergic data ferrying (paper, section III) on two Crazyflies through cflib: examples/stigmergy.yaml
# with the driver and the addresses changed, nothing else (the flights' own scale: a 6 m square, a 0.2 m
# contact range, 1 m layers, speeds 0.1..0.5 m/s, pheromone decay T = 45 s).
#
#   shell 1:  hail emulate crazyflie --count 2      # Crazyflies on udp://127.0.0.1:19850, :19851
#   shell 2:  hail run examples/stigmergy_crazyflie.yaml
#
# The emulator boots them on the ground at (0, 0) and (1, 0), beside user1; the launch takes them to
# 1 m and 2 m. For Bitcraze's firmware SITL the same addresses work; for real Crazyflies use their
# radio URIs (address: radio://0/80/2M/E7E7E7E701, ...) and a position system (docs/crazyflie.md).
#
# Prediction (hail_algorithms.stigmergy.analysis.predict; docs/stigmergy.md): perimeter P = 24 m,
# N = 2 ferries, final speed s* = (s_min + sqrt(s_min^2 + 4 P (s_max - s_min) / (N T))) / 2 = 0.38 m/s
# for both, half the route (12 m) between them. A Crazyflie flies about 7 minutes on a battery (the
# emulator drains it at that rate): the run is 400 s.
world:
  origin: {lat_deg: -34.9285, lon_deg: 138.6007, alt_m: 50.0}
  geofence:
    polygon: [[-2, -2], [8, -2], [8, 8], [-2, 8]]
    altitude_min_m: -0.5
    altitude_max_m: 5.0
  limits: {max_speed_m_s: 0.5}
  comms: {model: disk, range_m: 0.2}   # the flights limited contact to 0.2 m horizontally

defaults:
  driver: crazyflie

vehicles:   # on the ground where the emulator boots them; launched to 1 m and 2 m
  - {id: ferry1, address: "udp://127.0.0.1:19850"}
  - {id: ferry2, address: "udp://127.0.0.1:19851"}

ground_nodes:   # traversed in this order
  - {id: user1, position: [0, 0, 0]}
  - {id: user2, position: [0, 6, 0]}
  - {id: user3, position: [6, 6, 0]}
  - {id: user4, position: [6, 0, 0]}

algorithm:
  name: stigmergy
  params: {s_min: 0.1, s_max: 0.5, decay_s: 45, packet_period_s: 1.0}

run:
  duration_s: 400
  seed: 7
  launch: {altitude_m: 1.0, separation_m: 1.0}
  on_stop: land   # a Crazyflie left hovering flies until its battery is flat

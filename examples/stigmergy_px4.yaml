# examples/stigmergy.yaml on two PX4 vehicles through MAVSDK: the algorithm, the users and every
# parameter are the same; the driver, the addresses and the origin (the emulator's default home)
# differ, and the run is 300 s of real time (the ferries' speeds settle within about 240 s).
#
#   shell 1:  hail emulate px4 --count 2          # PX4-like vehicles on 127.0.0.1:14540, :14541
#   shell 2:  hail run examples/stigmergy_px4.yaml
#
# For PX4 SITL, the same addresses work (SITL instance i sends to 14540 + i); for a Pixhawk on a
# telemetry radio use e.g. address: serial:///dev/ttyUSB0:57600 (docs/px4.md).
world:
  origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}
  geofence:
    polygon: [[-2, -2], [8, -2], [8, 8], [-2, 8]]
    altitude_min_m: -0.5
    altitude_max_m: 5.0
  limits: {max_speed_m_s: 0.5}
  comms: {model: disk, range_m: 0.2}   # the flights limited contact to 0.2 m horizontally

defaults:
  driver: mavsdk

vehicles:   # on the ground where the emulator boots them; launched to 2 m and 1 m
  - {id: ferry1, address: "udpin://127.0.0.1:14540", options: {system_id: 1}}
  - {id: ferry2, address: "udpin://127.0.0.1:14541", options: {system_id: 2}}

ground_nodes:   # traversed in this order
  - {id: user1, position: [0, 0, 0]}
  - {id: user2, position: [0, 6, 0]}
  - {id: user3, position: [6, 6, 0]}
  - {id: user4, position: [6, 0, 0]}

algorithm:
  name: stigmergy
  params: {s_min: 0.1, s_max: 0.5, decay_s: 45, packet_period_s: 1.0}

run:
  duration_s: 300
  seed: 7
  launch: {altitude_m: 1.0, separation_m: 1.0}

# Stigmergic data ferrying (paper, section III) on two PX4 vehicles through MAVSDK, scaled to what GPS
# allows: examples/stigmergy.yaml's 6 m square, 0.2 m contact range and 1 m layers are below GPS noise
# (horizontal p95 about 0.5 m, vertical 0.2-0.35 m) and below SITL's home (1 to 1.6 m above the origin).
#
#   shell 1:  hail emulate px4 --count 2          # PX4-like vehicles on 127.0.0.1:14540, :14541
#   shell 2:  hail run examples/stigmergy_px4.yaml
#
# For PX4 SITL, the same addresses work (SITL instance i sends to 14540 + i); for a Pixhawk on a
# telemetry radio use e.g. address: serial:///dev/ttyUSB0:57600 (docs/px4.md).
#
# Geometry: four users on a 60 m square (perimeter P = 240 m), two ferries (N = 2), a 3 m contact
# range (six times the horizontal GPS p95), layers at 6 m and 3 m above the origin, speeds 1.5 to 4 m/s.
#
# Predictions (hail_algorithms.stigmergy.analysis.predict, eq. 3 and P/N; docs/stigmergy.md):
#   python -c "from hail_algorithms.stigmergy.analysis import predict;
#              print(predict([(0, 0), (0, 60), (60, 60), (60, 0)], 2, 1.5, 4.0, 120))"
#   final speed s* = (s_min + sqrt(s_min^2 + 4 P (s_max - s_min) / (N T))) / 2
#                  = (1.5 + sqrt(2.25 + 4 * 240 * 2.5 / 240)) / 2 = 2.5 m/s (both ferries)
#   separation     P / N = 120 m (half the route between the ferries)
#   service time   P / N / s* = 48 s at every user; dissemination time 96 s
# The band [1.5, 4] m/s and T = 120 s were chosen so that the ferries settle within the run: starting
# together near user1 (where the emulator boots them, 5 m apart), on the simulator with this geometry
# (`benchmarks/px4_flight.py examples/stigmergy_px4.yaml --sim`: this file with driver sim, the vehicles
# starting on the ground at (0, 0) and (5, 0), the driver's 2 m/s^2 goto ramp as the acceleration limit,
# stopping at each user) both final speeds are within 3.1 % of 2.5 m/s and the separation within 1.9 % of
# 120 m for any run of 230 s or more (at 330 s: 2.1 % and 0.9 %; at 205-225 s the speeds are 5.0 % off,
# at 200 s 7 %). The 330 s leave room for connecting, arming and climbing (about 10 s on PX4) and for
# PX4's slower response. Finite acceleration makes every leg about speed / accel longer (the ferries
# then read a lower pheromone and fly a little faster than s*); the contact range makes it about 3 m
# shorter; the two nearly cancel here.
# Measured with benchmarks/px4_flight.py (the emulator, 330 s): see docs/px4.md.
world:
  origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}
  geofence:   # 15 m of room around the users: GPS wander, braking and the turns at the corners
    polygon: [[-15, -15], [75, -15], [75, 75], [-15, 75]]
    altitude_min_m: -2.0    # SITL's home reads 1 to 1.6 m above the origin, and wanders
    altitude_max_m: 15.0
  limits: {max_speed_m_s: 4.0}
  comms: {model: disk, range_m: 3.0}   # also the ferries' arrival tolerance

defaults:
  driver: mavsdk

vehicles:   # on the ground where the emulator boots them: (0, 0) and (5, 0); launched to 6 m and 3 m
  - {id: ferry1, address: "udpin://127.0.0.1:14540", options: {system_id: 1}}
  - {id: ferry2, address: "udpin://127.0.0.1:14541", options: {system_id: 2}}

ground_nodes:   # traversed in this order
  - {id: user1, position: [0, 0, 0]}
  - {id: user2, position: [0, 60, 0]}
  - {id: user3, position: [60, 60, 0]}
  - {id: user4, position: [60, 0, 0]}

algorithm:
  name: stigmergy
  # arrival: horizontally within the contact range (3 m), vertically within 1 m of the layer (the GPS
  # altitude p95 is 0.2-0.35 m and SITL's home wanders by about 0.7 m)
  params: {s_min: 1.5, s_max: 4.0, decay_s: 120, packet_period_s: 1.0, vertical_tolerance_m: 1.0}

run:
  duration_s: 330
  seed: 7
  # layers 3 m apart, the lowest 3 m above the origin (about 1.5 to 2 m above SITL's home); the
  # altitude tolerance is above the vertical GPS p95
  launch: {altitude_m: 3.0, separation_m: 3.0, tolerance_m: 0.5}

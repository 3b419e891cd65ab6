# examples/patrol.yaml on two PX4 vehicles through MAVSDK, with legs sized for GPS: a 40 m square
# flown at 2 m/s (20 s a leg, 80 s a lap), each vehicle in its own altitude layer.
#
#   shell 1:  hail emulate px4 --count 2          # PX4-like vehicles on 127.0.0.1:14540, :14541
#   shell 2:  hail run examples/patrol_px4.yaml
#
# For PX4 SITL the same addresses work (SITL instance i sends to 14540 + i; docs/px4.md).
# Expected: every leg, arrival to arrival, takes about 40 m / 2 m/s = 20 s (the 2 m arrival tolerance
# shortens a leg by about 2 m, the driver's 2 m/s^2 ramp up and down lengthens it by about 1 s).
world:
  origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}
  geofence:   # 15 m of room around the square: GPS wander, braking, the turns at the corners
    frame: local
    polygon: [[-15, -15], [55, -15], [55, 55], [-15, 55]]
    altitude_min_m: -2.0    # SITL's home reads 1 to 1.6 m above the origin, and wanders
    altitude_max_m: 15.0
  limits: {max_speed_m_s: 3.0, max_vertical_speed_m_s: 2.0}
  readiness: {max_telemetry_age_s: 1.0}

defaults:
  driver: mavsdk

vehicles:   # on the ground where the emulator boots them: (0, 0) and (5, 0); launched to 6 m and 3 m
  - {id: ferry1, address: "udpin://127.0.0.1:14540", options: {system_id: 1}}
  - {id: ferry2, address: "udpin://127.0.0.1:14541", options: {system_id: 2}}

algorithm:
  name: patrol
  params:
    waypoints: [[0, 0], [40, 0], [40, 40], [0, 40]]
    speed_m_s: 2.0
    tolerance_m: 2.0            # arrival, horizontally: four times the horizontal GPS p95 (about 0.5 m)
    vertical_tolerance_m: 1.0   # in altitude: the GPS p95 is 0.2-0.35 m, SITL's home wanders by ~0.7 m

run:
  duration_s: 240
  seed: 1
  autonomy: when_ready
  on_stop: hold
  # layers 3 m apart, the lowest 3 m above the origin; the altitude tolerance above the vertical GPS p95
  launch: {altitude_m: 3.0, separation_m: 3.0, stagger_s: 2.0, tolerance_m: 0.5}
  log: {format: jsonl}

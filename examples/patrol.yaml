# Three vehicles patrol a 40 m x 30 m rectangle for 900 s.
# Change `driver: sim` to `driver: mock` to run the same algorithm on the test double.
world:
  origin: {lat_deg: -35.363261, lon_deg: 149.165230, alt_m: 584.0}
  geofence:
    frame: local
    polygon: [[-10, -10], [50, -10], [50, 40], [-10, 40]]
    altitude_min_m: -1.0
    altitude_max_m: 30.0
  limits: {max_speed_m_s: 5.0, max_vertical_speed_m_s: 2.0}
  readiness: {max_telemetry_age_s: 1.0}

defaults:
  driver: sim

vehicles:
  - {id: ferry1, start: [0, 0, 0]}
  - {id: ferry2, start: [2, 0, 0]}
  - {id: ferry3, start: [4, 0, 0]}

algorithm:
  name: patrol
  params:
    waypoints: [[0, 0], [40, 0], [40, 30], [0, 30]]
    speed_m_s: 2.0

run:
  duration_s: 900
  seed: 1
  autonomy: when_ready
  on_stop: hold
  launch: {altitude_m: 10.0, separation_m: 2.0, stagger_s: 2.0}
  log: {format: jsonl}

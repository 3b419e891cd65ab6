# Defaults for vehicles that name no driver or leave options out.
defaults:
  driver: mock
  options: {telemetry_period_s: 0.25, climb_rate_m_s: 3.0}
vehicles:
  - {id: a, start: [0, 0, 0]}
  - {id: b, start: [2, 0, 0], options: {climb_rate_m_s: 1.5}}
  - {id: c, driver: sim, start: [4, 0, 0], options: {}}
algorithm:
  name: patrol
  params: {waypoints: [[0, 0], [10, 0]], speed_m_s: 2.0}
run:
  duration_s: 30

# The second vehicle names a driver that does not exist.
vehicles:
  - {id: a, driver: sim, start: [0, 0, 0]}
  - {id: b, driver: simm, start: [2, 0, 0]}
algorithm:
  name: patrol
  params: {waypoints: [[0, 0], [10, 0]], speed_m_s: 2.0}
run:
  duration_s: 30

# expect: formation.lambda: r_r = spacing - lambda must be > 0
# repulsion radius r_r = spacing - lambda below zero
name: broken
vehicles:
  list:
  - id: 1
    start: [0, 0]
  - id: 2
    start: [10, 0]
  - id: 3
    start: [20, 0]
formation: {spacing: 10.0, angle: 90deg, lambda: 12.0}
target:
  position: [100, 50]
  approach_angle: 0deg
  reach_radius: 5.0
safety_radius: 1.0

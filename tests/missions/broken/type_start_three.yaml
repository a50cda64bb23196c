# expect: vehicles.list[0].start: Tuple should have at most 2 items
# a start with three coordinates
name: broken
vehicles:
  list:
  - id: 1
    start: [0, 0, 5]
  - id: 2
    start: [10, 0]
  - id: 3
    start: [20, 0]
formation: {spacing: 10.0, angle: 90deg}
target:
  position: [100, 50]
  approach_angle: 0deg
  reach_radius: 5.0
safety_radius: 1.0

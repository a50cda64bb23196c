# expect: target.position[0]: Input should be less than or equal to 100000
# a target a million km away
name: broken
vehicles:
  list:
  - id: 1
    start: [0, 0]
  - id: 2
    start: [10, 0]
  - id: 3
    start: [20, 0]
formation: {spacing: 10.0, angle: 90deg}
target:
  position: [1000000000.0, 0]
  approach_angle: 0deg
  reach_radius: 5.0
safety_radius: 1.0

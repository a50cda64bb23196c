# expect: target.approach_angle: cannot read angle '45 degrees'
# an angle in a unit that is not deg or rad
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
  position: [100, 50]
  approach_angle: 45 degrees
  reach_radius: 5.0
safety_radius: 1.0

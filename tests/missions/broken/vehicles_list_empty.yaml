# expect: vehicles: list is empty
# an empty vehicle list
name: broken
vehicles:
  list: []
formation: {spacing: 10.0, angle: 90deg}
target:
  position: [100, 50]
  approach_angle: 0deg
  reach_radius: 5.0
safety_radius: 1.0

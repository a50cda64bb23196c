# expect: vehicles.count: Input should be less than or equal to 5000
# a million vehicles
name: broken
vehicles:
  count: 1000000
  start_region:
    x: [0, 30]
    y: [0, 30]
formation: {spacing: 10.0, angle: 90deg}
target:
  position: [100, 50]
  approach_angle: 0deg
  reach_radius: 5.0
safety_radius: 1.0

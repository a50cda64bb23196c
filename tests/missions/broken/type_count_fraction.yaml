# expect: vehicles.count: Input should be a valid integer
# half a vehicle
name: broken
vehicles:
  count: 2.5
  start_region:
    x: [0, 30]
    y: [0, 30]
formation: {spacing: 10.0, angle: 90deg}
target:
  position: [100, 50]
  approach_angle: 0deg
  reach_radius: 5.0
safety_radius: 1.0

# expect: vehicles.start_region: cannot place 50 vehicles 4 m apart
# more vehicles than the start region holds
name: broken
vehicles:
  count: 50
  start_region:
    x: [0, 10]
    y: [0, 10]
    min_spacing: 4.0
formation: {spacing: 10.0, angle: 90deg}
target:
  position: [100, 50]
  approach_angle: 0deg
  reach_radius: 5.0
safety_radius: 1.0

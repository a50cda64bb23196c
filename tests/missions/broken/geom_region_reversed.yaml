# expect: vehicles.start_region: x must be [min, max]
# a start region given as [max, min]
name: broken
vehicles:
  count: 3
  start_region:
    x: [30, 0]
    y: [0, 30]
formation: {spacing: 10.0, angle: 90deg}
target:
  position: [100, 50]
  approach_angle: 0deg
  reach_radius: 5.0
safety_radius: 1.0

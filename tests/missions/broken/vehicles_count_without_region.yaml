# expect: vehicles: count needs a start_region to place the vehicles
# count with nowhere to put them
name: broken
vehicles: {count: 3}
formation: {spacing: 10.0, angle: 90deg}
target:
  position: [100, 50]
  approach_angle: 0deg
  reach_radius: 5.0
safety_radius: 1.0

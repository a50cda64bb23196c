# expect: flight.altitude: the vehicles fly at 100..140 m
# altitude layers that climb out of the band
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
  approach_angle: 0deg
  reach_radius: 5.0
safety_radius: 1.0
flight: {altitude: 100.0, layer_step: 20.0}

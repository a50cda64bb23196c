# expect: home.lat: Input should be less than or equal to 90
# a latitude past the pole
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
home: {lat: 91.0, lon: 8.5, alt: 488.0}

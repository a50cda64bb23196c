# expect: obstacles[0].polyline.points: Tuple should have at least 2 items
# a wall of one point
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
obstacles:
- polyline:
    points:
    - [50, 0]

# expect: legs[1].track[1].position: is within safety_radius 1 of obstacles[0]: the leader can never reach it
# a track through an obstacle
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
safety_radius: 1.0
legs:
- {position: [100, 0], approach_angle: 0deg, reach_radius: 5.0}
- track: [{t: 0, position: [100, 0]}, {t: 30, position: [150, 50]}]
  approach_angle: 0deg
  reach_radius: 5.0
obstacles:
- circle: {center: [150, 50], radius: 10}

# expect: target: velocity moves a position: give position with it
# a velocity on a track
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
target:
  track: [{t: 0, position: [100, 0]}, {t: 10, position: [110, 0]}]
  velocity: [1, 0]
  approach_angle: 0deg
  reach_radius: 5.0

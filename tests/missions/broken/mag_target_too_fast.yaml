# expect: target.velocity: the target moves at up to 20 m/s, not below limits.max_speed 15: the swarm could never catch it
# a target faster than the vehicles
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
target: {position: [100, 0], velocity: [0, 20], approach_angle: 0deg, reach_radius: 5.0}

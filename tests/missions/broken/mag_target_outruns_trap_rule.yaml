# expect: target.velocity: the target moves at up to 14.5 m/s: the leader (limits.max_speed 15) would close on it slower than the trap rule's 0.667 m/s
# a target the leader could close on only at 0.5 m/s: the trap rule would hand the lead on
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
target: {position: [100, 0], velocity: [14.5, 0], approach_angle: 0deg, reach_radius: 5.0}

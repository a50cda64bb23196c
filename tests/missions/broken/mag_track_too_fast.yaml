# expect: legs[0].track: the target moves at up to 50 m/s, not below limits.max_speed 15
# a track leg flown at 50 m/s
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
- track: [{t: 0, position: [100, 0]}, {t: 2, position: [200, 0]}]
  approach_angle: 0deg
  reach_radius: 5.0

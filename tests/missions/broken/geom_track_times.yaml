# expect: legs[1]: track[2].t: 10 s is not after track[1].t 20 s: waypoint times must increase
# a track whose third waypoint comes before the second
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
- track:
  - {t: 0, position: [100, 0]}
  - {t: 20, position: [150, 0]}
  - {t: 10, position: [200, 0]}
  approach_angle: 0deg
  reach_radius: 5.0

# expect: vehicles.list[0].link: link 'udp://10.0.0.2:14540'
# a link scheme nobody speaks
name: broken
vehicles:
  list:
  - id: 1
    start: [0, 0]
    link: udp://10.0.0.2:14540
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

# expect: vehicles.list[1].link: link 'udpout://10.0.0.2:99999': port '99999' is not a number in 1..65535
# a link port past 65535
name: broken
vehicles:
  list:
  - id: 1
    start: [0, 0]
  - id: 2
    start: [10, 0]
    link: udpout://10.0.0.2:99999
  - id: 3
    start: [20, 0]
formation: {spacing: 10.0, angle: 90deg}
target:
  position: [100, 50]
  approach_angle: 0deg
  reach_radius: 5.0
safety_radius: 1.0

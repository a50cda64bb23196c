# expect: vehicles.list[2].system_id: system id 1 is vehicle 1's too, on the same link udpout://10.0.0.2:14580
# two vehicles with one system id on one shared link
name: broken
vehicles:
  list:
  - id: 1
    start: [0, 0]
    link: udpout://10.0.0.2:14580
  - id: 2
    start: [10, 0]
    link: udpout://10.0.0.3:14580
  - id: 3
    start: [20, 0]
    system_id: 1
    link: udpout://10.0.0.2:14580
formation: {spacing: 10.0, angle: 90deg}
target:
  position: [100, 50]
  approach_angle: 0deg
  reach_radius: 5.0
safety_radius: 1.0

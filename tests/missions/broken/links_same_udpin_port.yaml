# expect: vehicles.list[1].link: udpin://127.0.0.1:14540 binds port 14540, which udpin://0.0.0.0:14540 binds too
# two vehicles listening on one UDP port
name: broken
vehicles:
  list:
  - id: 1
    start: [0, 0]
    link: udpin://0.0.0.0:14540
  - id: 2
    start: [10, 0]
    link: udpin://127.0.0.1:14540
  - id: 3
    start: [20, 0]
    link: udpin://0.0.0.0:14542
formation: {spacing: 10.0, angle: 90deg}
target:
  position: [100, 50]
  approach_angle: 0deg
  reach_radius: 5.0
safety_radius: 1.0

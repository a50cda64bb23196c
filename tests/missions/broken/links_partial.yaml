# expect: vehicles: give a link for every vehicle (real aircraft) or for none (bundled stub), or vehicles.link for those without one: vehicle(s) [3] have none
# links for some vehicles only
name: broken
vehicles:
  list:
  - id: 1
    start: [0, 0]
    link: udpin://0.0.0.0:14540
  - id: 2
    start: [10, 0]
    link: udpin://0.0.0.0:14541
  - id: 3
    start: [20, 0]
formation: {spacing: 10.0, angle: 90deg}
target:
  position: [100, 50]
  approach_angle: 0deg
  reach_radius: 5.0
safety_radius: 1.0

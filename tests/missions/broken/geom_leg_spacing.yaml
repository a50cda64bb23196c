# expect: legs[1].formation.spacing: 1 leaves a repulsion radius spacing - lambda = 0.5, not above safety_radius 1
# a leg whose formation is tighter than the safety radius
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
- {position: [200, 0], approach_angle: 0deg, reach_radius: 5.0, formation: {spacing: 1.0}}

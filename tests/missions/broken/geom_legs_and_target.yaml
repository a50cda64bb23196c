# expect: legs: give either target (one leg) or legs, not both
# a target and legs: which one is flown?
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
target: {position: [100, 0], approach_angle: 0deg, reach_radius: 5.0}
legs:
- {position: [100, 0], approach_angle: 0deg, reach_radius: 5.0}

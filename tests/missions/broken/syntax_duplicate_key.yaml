# expect: line 13: invalid YAML: duplicate key 'formation' (first at line 12)
# formation given twice: YAML would keep the second silently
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
formation: {spacing: 20.0, angle: 0deg}
target:
  position: [100, 50]
  approach_angle: 0deg
  reach_radius: 5.0
safety_radius: 1.0

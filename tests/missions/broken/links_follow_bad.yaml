# expect: target.follow.link: 
# a followed target on a link that does not parse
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
target:
  follow: {link: "carrier-pigeon://somewhere", system_id: 42}
  approach_angle: 0deg
  reach_radius: 5.0

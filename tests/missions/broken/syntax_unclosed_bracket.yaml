# expect: invalid YAML
# a flow sequence never closed
name: [unclosed
formation: {spacing: 10}

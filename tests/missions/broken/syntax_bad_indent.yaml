# expect: line 5: invalid YAML: expected <block end>
# a key indented under a scalar
name: x
formation: {spacing: 10.0, angle: 90deg}
  target: 1

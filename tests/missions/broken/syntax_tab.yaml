# expect: invalid YAML
# a tab used for indentation
name: x
formation:
	spacing: 10

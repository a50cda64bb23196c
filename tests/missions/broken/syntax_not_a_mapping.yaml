# expect: a mission is a mapping of keys
# a list at the top level
- name: x
- formation: {}

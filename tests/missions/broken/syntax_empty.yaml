# expect: a mission is a mapping of keys
# nothing but comments

topology:
  rule: uniform

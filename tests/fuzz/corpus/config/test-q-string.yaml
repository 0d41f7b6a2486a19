algorithm:
  q: fast

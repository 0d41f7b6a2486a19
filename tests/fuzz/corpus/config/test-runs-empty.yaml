algorithm:
  runs: []

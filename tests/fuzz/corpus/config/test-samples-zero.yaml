scenario:
  samples: 0

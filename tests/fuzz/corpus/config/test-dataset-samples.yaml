scenario:
  kind: dataset
  samples: 60

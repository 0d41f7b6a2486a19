scenario:
  kind: dataset
  features: {kind: quadratic}
  dataset:
    path: a-{id}.parquet
    gamma: 0.9
algorithm: {iterations: 5}

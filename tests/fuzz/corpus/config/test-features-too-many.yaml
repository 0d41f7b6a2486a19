scenario:
  kind: dataset
  features: {kind: polynomial, degree: 4}
  dataset: {path: "a-{id}.csv", state: "s_{0..9}", next_state: "n_{0..9}", gamma: 0.9}
algorithm: {iterations: 5}

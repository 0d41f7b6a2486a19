scenario:
  kind: dataset
  features: {kind: quadratic, degree: 3}
  dataset: {path: "a-{id}.csv", state: [y], next_state: [y2], gamma: 0.9}
algorithm: {iterations: 5}

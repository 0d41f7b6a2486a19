swarm: {agents: 3}
scenario:
  kind: dataset
  features: {kind: quadratic}
  dataset: {path: fleet.csv, state: [y], next_state: [y2], gamma: 0.9}
algorithm: {iterations: 5}

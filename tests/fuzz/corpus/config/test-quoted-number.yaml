topology:
  kind: random_geometric
  radius: "0.2"

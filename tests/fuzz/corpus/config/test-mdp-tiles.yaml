scenario:
  kind: finite_mdp
  mdp:
    states: 24
    features: 5

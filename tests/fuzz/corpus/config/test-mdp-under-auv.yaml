scenario:
  mdp:
    states: 24

scenario:
  kind: finite_mdp
  importance: exact

scenario:
  kind: finite_mdp
  samples: 62
  mdp:
    episode_length: 4
algorithm:
  minibatch: 2

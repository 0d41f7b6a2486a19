scenario:
  kind: cartpole

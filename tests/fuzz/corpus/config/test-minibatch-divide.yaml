# B = 7 does not divide N = 60.
scenario:
  samples: 60
algorithm:
  minibatch: 7

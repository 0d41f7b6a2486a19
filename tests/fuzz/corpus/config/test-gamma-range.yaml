scenario:
  auv:
    T: 0.1
    gamma: 1.0

scenario:
  auv:
    I_z: 0.5
    N_rdot: 0.7

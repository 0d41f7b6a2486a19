# The averaging rule is column-stochastic only; the default runs include fast_diffusion.
swarm:
  agents: 8
topology:
  radius: 0.5
  rule: averaging

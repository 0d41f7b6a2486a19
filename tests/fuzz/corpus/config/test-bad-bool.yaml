output:
  dir: results/x
  plot: maybe

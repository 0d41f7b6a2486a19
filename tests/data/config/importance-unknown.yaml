scenario:
  importance: weighted

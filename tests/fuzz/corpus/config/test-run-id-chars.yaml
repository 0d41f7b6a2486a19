swarm:
  run_id: my run

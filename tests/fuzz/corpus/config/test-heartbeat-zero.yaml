dds:
  domain: 3
  heartbeat_ms: 0

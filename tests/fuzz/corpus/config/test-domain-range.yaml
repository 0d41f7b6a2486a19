dds:
  domain: 233

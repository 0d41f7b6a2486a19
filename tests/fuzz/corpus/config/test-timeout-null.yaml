dds:
  iteration_timeout_s:
  end_timeout_s: 10
